"""PopMLP's written-out backward against autograd's (docs/engineering.md, "The MLP's backward written
out"): one lane's part of the default recipe (forward, losses, backward) both ways, alternated in one
process on one torch thread; then the weight gradient of a thin layer both ways round, hᵀ g and
(gᵀ h)ᵀ, with the bits compared. With `--profile`, torch's profiler's top ops over 10 parts each way;
with `masac` or `maddpg`, whole iterations of that learner alternated instead. Run it twice: the
machine's speed drifts.

    python docs/benchmarks/mlp_backward.py
    python docs/benchmarks/mlp_backward.py --profile
    python docs/benchmarks/mlp_backward.py masac
"""
import statistics
import sys
import time

import torch

from ab_setup import batch_after_rollout  # beside this script (docs/benchmarks)
from tirelay import RelayConfig
from tirelay.train.allocator import keep_freed_memory
from tirelay.train.config import TrainConfig
from tirelay.train.networks import nets
from tirelay.train.networks.nets import hidden_activation

torch.set_num_threads(1)
keep_freed_memory()
written_out = nets.PopMLP.forward


def autograd_forward(self, x, first_bias=None):
    """The forward before the written-out backward: autograd's nodes, activations out of place."""
    x_, last = x, len(self.weights) - 1
    for k, (w, b) in enumerate(zip(self.weights, self.biases)):
        x_ = torch.baddbmm(b if first_bias is None or k else b + first_bias, x_, w)
        if k < last:
            x_ = hidden_activation(self.act)(x_)
    return x_


if len(sys.argv) > 1 and sys.argv[1] in ("masac", "maddpg"):
    from tirelay.train.algos import make_learner

    algo = sys.argv[1]
    learner = make_learner(RelayConfig(), TrainConfig.from_dict({"algo": algo, "seeds": 1, "warmup_steps": 0}))
    learner.iterate()
    times = {"autograd": [], "written out": []}
    for _ in range(15):
        for name, forward in (("autograd", autograd_forward), ("written out", written_out)):
            nets.PopMLP.forward = forward
            t0 = time.perf_counter()
            learner.iterate()
            times[name].append((time.perf_counter() - t0) * 1e3)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{algo}, an iteration (32 env steps and updates): " + ", ".join(f"{k} {v:.1f} ms" for k, v in med.items())
          + f" (medians of 15); autograd / written out {med['autograd'] / med['written out']:.3f}")
    sys.exit()

tc = TrainConfig.from_dict({"algo": "mappo", "seeds": 1})
learner, batch, perm_a, perm_c = batch_after_rollout(tc)
m = perm_c.shape[1] // tc.minibatches // 2  # one of two lanes' parts of a minibatch
cnt = torch.full((perm_a.shape[0],), float(2 * m))


def part() -> list[torch.Tensor]:
    return learner._part_grads(batch, perm_a[:, :m], perm_c[:, :m], cnt, 2 * m, True)[0]


if "--profile" in sys.argv:
    from torch.profiler import ProfilerActivity, profile

    for name, forward in (("autograd", autograd_forward), ("written out", written_out)):
        nets.PopMLP.forward = forward
        for _ in range(3):
            part()
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(10):
                part()
        print(f"{name}, 10 parts:")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))
    sys.exit()

times = {"autograd": [], "written out": []}
grads = {}
for _ in range(30):
    for name, forward in (("autograd", autograd_forward), ("written out", written_out)):
        nets.PopMLP.forward = forward
        grads[name] = part()
        t0 = time.perf_counter()
        for _ in range(5):
            part()
        times[name].append((time.perf_counter() - t0) / 5 * 1e3)
same = all(torch.equal(a, b) for a, b in zip(grads["autograd"], grads["written out"]) if a is not None)
print(f"a part of {m} rows a member: " + ", ".join(f"{k} {statistics.median(v):.2f} ms" for k, v in times.items())
      + f" (medians of 30); gradients the same bits: {same}")

for P, B, i, o in ((3, m, 64, 3), (1, m, 64, 1), (3, m, 64, 64)):
    h, g = torch.randn(P, B, i), torch.randn(P, B, o)
    ways = {"h^T g": lambda: h.transpose(1, 2).bmm(g), "(g^T h)^T": lambda: g.transpose(1, 2).bmm(h).transpose(1, 2)}
    res = {}
    for name, fn in ways.items():
        fn()
        t0 = time.perf_counter()
        for _ in range(200):
            out = fn()
        res[name] = ((time.perf_counter() - t0) / 200 * 1e6, out)
    equal = torch.equal(res["h^T g"][1], res["(g^T h)^T"][1])
    print(f"weight gradient ({P}, {B}, {i}) -> {o}: " + ", ".join(f"{k} {v[0]:.0f} us" for k, v in res.items())
          + f"; the same bits: {equal}")
