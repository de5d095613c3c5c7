"""Where one PPO update of the default recipe spends its time, and what the levers left would buy
(docs/engineering.md, "Where the update's time goes"). After a real rollout, on one torch thread:

    python docs/benchmarks/update_costs.py            # run from a checkout; ~1 minute
    python docs/benchmarks/update_costs.py part & python docs/benchmarks/update_costs.py part; wait
                                                    # one lane's part in each of two processes at once

prints one lane's part (half a minibatch) alone, its count of torch calls from Python, two parts at
once on two threads, the minibatch gradient (forward + backward of actors and critic) on 1 and 2
lanes (all of these with the update's functions in TorchScript, as the learner runs them, then as
plain Python: train/networks/scripted.py), the
once-per-update training batch (values, GAE), the per-minibatch clip and Adam step (for-loop,
foreach and fused Adam; foreach is what the learner uses, bit for bit the for-loop's result), and
float32 against bfloat16 for the actor's 64-wide layer (this CPU has AMX; the learner does not
use bfloat16).
"""
import sys
import threading
import time

import torch
from torch.overrides import TorchFunctionMode

from tirelay import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.allocator import keep_freed_memory
from tirelay.train.config import TrainConfig
from tirelay.train.networks.nets import clip_grad_norm_per_member
from tirelay.train.networks.scripted import lanes_calls, python_only

keep_freed_memory()
torch.set_num_threads(1)


def ms(fn, n: int = 20) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return 1e3 * (time.perf_counter() - t0) / n


tc = TrainConfig.from_dict({"algo": "mappo", "seeds": 1})
learners = {lanes: make_learner(RelayConfig(), tc, lanes=lanes, processes=False) for lanes in (1, 2)}  # thread lanes
for learner in learners.values():
    learner.iterate()
    learner.collect()
learner = learners[1]
with torch.no_grad():
    batch = learner._training_batch()
    print(f"training batch (values, GAE, once per update)  {ms(learner._training_batch, 5):7.2f} ms")
perm_c, perm_a = learner._permutations(batch.obs.shape[1], batch.state.shape[1])
rows = perm_c.shape[1] // tc.minibatches
cnt = torch.ones(perm_a.shape[0]) * rows
# lane k's half of the first minibatch: rows k, k + 2, ...
parts = [(perm_a[:, :rows][:, lane::2], perm_c[:, :rows][:, lane::2]) for lane in (0, 1)]


def part(lane: int = 0) -> None:
    learner._part_grads(batch, *parts[lane], cnt, rows, True)


if sys.argv[1:] == ["part"]:  # one half-minibatch part, alone in this process
    print(f"one lane's part alone in its process                {ms(part, 200):7.2f} ms")
    sys.exit()


class CountCalls(TorchFunctionMode):
    calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        CountCalls.calls += 1
        return func(*args, **(kwargs or {}))


def lane_costs(how: str) -> None:
    """One lane's part alone and beside the other lane's, and the minibatch on 1 and 2 lanes."""
    print(f"-- the update's functions {how}")
    print(f"one lane's part alone                               {ms(part, 50):7.2f} ms")
    CountCalls.calls = 0
    with CountCalls(), lanes_calls():  # as a lane runs it
        learner._loss(batch, *parts[0], cnt, rows, True)
    print(f"torch calls from Python in its forward pass        {CountCalls.calls:7d} (ops, views, attribute reads)")
    times: list[float] = []

    def timed_parts(lane: int) -> None:
        torch.set_num_threads(1)  # per thread, as the learner's lane pool does
        for _ in range(50):
            t0 = time.perf_counter()
            part(lane)
            times.append(1e3 * (time.perf_counter() - t0))

    other = threading.Thread(target=timed_parts, args=(1,))
    other.start()
    timed_parts(0)
    other.join()
    print(f"two lanes' parts at once, threads of one process   {sorted(times)[len(times) // 2]:7.2f} ms each (median)")
    for lanes, other in learners.items():
        def grads(other=other):
            other.opt.zero_grad(set_to_none=True)
            other._minibatch_grads(batch, perm_a[:, :rows], perm_c[:, :rows])
        print(f"minibatch gradient on {lanes} lane{'s' if lanes > 1 else ' '}                   {ms(grads):7.2f} ms")


lane_costs("in TorchScript (what the learner runs)")
with python_only():
    lane_costs("as plain Python (TIRELAY_TORCHSCRIPT=0: the same bits)")
actor, critic = list(learner.actor.parameters()), list(learner.critic.parameters())
print(f"clip (actors and critic, per minibatch)        "
      f"{ms(lambda: (clip_grad_norm_per_member(actor, 0.5), clip_grad_norm_per_member(critic, 0.5))):7.2f} ms")
for kind in ({"foreach": False}, {"foreach": True}, {"fused": True}):
    opt = torch.optim.Adam([{"params": actor}, {"params": critic}], lr=3e-4, eps=1e-5, **kind)
    print(f"Adam step {str(kind):36s} {ms(opt.step):7.2f} ms")

P, B, H = learner.actor.pop, rows, tc.hidden
for dtype in (torch.float32, torch.bfloat16):
    x, w, g = torch.randn(P, B, H, dtype=dtype), torch.randn(P, H, H, dtype=dtype), torch.randn(P, B, H, dtype=dtype)
    print(f"{str(dtype):15s} ({P}, {B}, {H}) x ({P}, {H}, {H}): matmul {ms(lambda: torch.bmm(x, w), 100):6.3f} ms, "
          f"weight gradient {ms(lambda: torch.bmm(x.transpose(1, 2), g), 100):6.3f} ms, "
          f"tanh {ms(lambda: torch.tanh(x), 100):6.3f} ms")
x = torch.randn(P, B, H)
print(f"cast of one ({P}, {B}, {H}) float32 activation to bfloat16        {ms(lambda: x.to(torch.bfloat16), 100):6.3f} ms")
