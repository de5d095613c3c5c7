"""What FlatAdam (train/learners/optim.py: Adam and the per-member clip on one flat buffer per
network) buys end to end, measured in one process: two learners with the same seed train side by
side, iteration for iteration, one with FlatAdam and one with torch.optim.Adam (foreach) and
`nets.clip_grad_norm_per_member`, as before FlatAdam (gradients set to None before each backward). Both compute the same bits (the test suite
checks it), so both do the same work, and they see the same machine moment by moment
(docs/engineering.md, "Less Python around the arithmetic"):

    python docs/benchmarks/optim_ab.py mappo 2                       # algo, threads (2 = update lanes)
    python docs/benchmarks/optim_ab.py mixgreedy 2 worlds=1024 rollout_steps=64 epochs=5 minibatches=4
    python docs/benchmarks/optim_ab.py masac 2                       # two intra-op threads

prints the median time of 40 iterations (and of their updates, for MAPPO) each way, their ratio
(torch / flat: above 1 means FlatAdam is faster), whether the two learners' parameters are still
identical at the end, and then one clip + step of each optimiser timed in isolation, both ways.
"""
import statistics
import sys
import time

import torch

from tirelay import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.networks.nets import clip_grad_norm_per_member

from ab_setup import ab_config  # beside this script (docs/benchmarks)


class TorchAdam(torch.optim.Adam):
    """torch's foreach Adam with the calls the learners make of FlatAdam: the clip as before, and
    fresh tensors where FlatAdam hands out its gradient buffer."""

    def clip_group(self, index: int, max_norm: float) -> torch.Tensor:
        return clip_grad_norm_per_member(self.param_groups[index]["params"], max_norm)

    def grad_views(self, index: int) -> list[torch.Tensor]:
        return [torch.empty_like(p) for p in self.param_groups[index]["params"]]

    def zero_grad_views(self) -> None:
        self.zero_grad(set_to_none=True)


def as_torch_adam(opt: torch.optim.Optimizer) -> TorchAdam:
    groups = [{"params": g["params"], "lr": g["lr"]} for g in opt.param_groups]
    return TorchAdam(groups, eps=opt.defaults["eps"], foreach=True)


algo, threads, tc, lanes, offpolicy = ab_config(sys.argv[1:])
learners = {"flat": make_learner(RelayConfig(), tc, lanes=lanes, processes=False),
            "torch": make_learner(RelayConfig(), tc, lanes=lanes, processes=False)}  # thread lanes, as measured
old = learners["torch"]
for name in ("opt", "actor_opt", "critic_opt", "alpha_opt"):
    if hasattr(old, name):
        setattr(old, name, as_torch_adam(getattr(old, name)))


def iteration(learner) -> tuple[float, float]:
    """(iteration s, update s); an off-policy iteration interleaves its updates with the env steps."""
    t0 = time.perf_counter()
    if offpolicy:
        learner.iterate()
        return time.perf_counter() - t0, time.perf_counter() - t0
    learner.collect()
    t1 = time.perf_counter()
    learner.update()
    return time.perf_counter() - t0, time.perf_counter() - t1


for learner in learners.values():  # warm-up: the allocator's pools, TorchScript's compilation
    iteration(learner)
ROUNDS = 40
times: dict[str, list[tuple[float, float]]] = {"flat": [], "torch": []}
for _ in range(ROUNDS):
    for name, learner in learners.items():
        times[name].append(iteration(learner))

how = f"{lanes} lane(s)" if not offpolicy else f"{threads} intra-op thread(s)"
print(f"{algo}, {tc.worlds} worlds x {tc.rollout_steps} steps" + ("" if offpolicy else
      f" x {tc.epochs} epochs x {tc.minibatches} minibatches") + f", {how}, {ROUNDS} iterations each way, interleaved")
for label, k in (("iteration", 0),) + ((("update", 1),) if not offpolicy else ()):
    flat, ref = (statistics.median(x[k] for x in times[n]) for n in ("flat", "torch"))
    print(f"{label:9s}  FlatAdam {1e3 * flat:7.1f} ms   torch Adam {1e3 * ref:7.1f} ms   torch / flat {ref / flat:.3f}")
same = all(torch.equal(p, q) for p, q in zip(learners["flat"].state_dict()["actor"].values(),
                                             old.state_dict()["actor"].values()))
print("actor parameters identical after training:", same)


def step_us(opt, n: int = 200) -> float:
    """Median µs of one clip + step of every group, in isolation, on the gradients the last update left
    (a huge max_norm: the clip measures the norms and scales by 1)."""
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        for index in range(len(opt.param_groups)):
            opt.clip_group(index, 1e30)
        opt.step()
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times)


for name in ("opt", "actor_opt", "critic_opt"):
    if hasattr(old, name):
        flat_opt, torch_opt = getattr(learners["flat"], name), getattr(old, name)
        tensors = sum(len(g["params"]) for g in torch_opt.param_groups)
        print(f"{name}: clip + step of {tensors} tensors in isolation: FlatAdam {step_us(flat_opt):.0f} µs, "
              f"torch Adam {step_us(torch_opt):.0f} µs")
