"""What the TorchScript functions (train/networks/scripted.py) buy end to end, measured in one process:
whole training iterations (rollout + update) alternate between the scripted functions and the same
functions as plain Python (`python_only()`, what TIRELAY_TORCHSCRIPT=0 runs: the same ops, the same
bits), so both see the same machine moment by moment (docs/engineering.md, "One call per chunk of
work"):

    python docs/benchmarks/torchscript_ab.py mappo 2                 # algo, threads (2 = update lanes)
    python docs/benchmarks/torchscript_ab.py mixgreedy 2 worlds=1024 rollout_steps=64 epochs=5 minibatches=4
    python docs/benchmarks/torchscript_ab.py maddpg 2                # what-if: TorchScript forced on

prints the median time of 40 iterations, of its rollout and of its update, each way, and their
ratios (Python / TorchScript: above 1 means TorchScript is faster). The learner itself runs
TorchScript only in MAPPO's update lanes (`lanes_calls`); for one lane and for MASAC / MADDPG
(whose whole iteration is timed, with warm-up ended early) the TorchScript side forces it on for
the whole iteration, to show what it would buy there.
"""
import contextlib
import statistics
import sys
import time

from tirelay import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.networks.scripted import lanes_calls, python_only

from ab_setup import ab_config  # beside this script (docs/benchmarks)

algo, threads, tc, lanes, offpolicy = ab_config(sys.argv[1:])
learner = make_learner(RelayConfig(), tc, lanes=lanes, processes=False)  # TorchScript is for thread lanes
forced = offpolicy or lanes == 1  # where the learner would not run TorchScript by itself


def iteration(scripted: bool) -> tuple[float, float]:
    """(rollout s, update s) of one iteration; an off-policy iteration interleaves them: all of it
    counts as update."""
    with contextlib.ExitStack() as stack:
        stack.enter_context(lanes_calls() if scripted and forced else python_only() if not scripted
                            else contextlib.nullcontext())
        t0 = time.perf_counter()
        if offpolicy:
            learner.iterate()
            return 0.0, time.perf_counter() - t0
        learner.collect()
        t1 = time.perf_counter()
        learner.update()
        return t1 - t0, time.perf_counter() - t1


for scripted in (True, False):  # warm-up: compiles the scripted functions, fills the allocator's pools
    iteration(scripted)
ROUNDS = 40
times: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
for _ in range(ROUNDS):
    for scripted in (True, False):
        times[scripted].append(iteration(scripted))

how = f"{lanes} lane(s)" if not offpolicy else f"{threads} intra-op thread(s)"
print(f"{algo}, {tc.worlds} worlds x {tc.rollout_steps} steps" + ("" if offpolicy else
      f" x {tc.epochs} epochs x {tc.minibatches} minibatches") + f", {how}, {ROUNDS} iterations each way, interleaved"
      + (", TorchScript forced on" if forced else ""))
med = {s: [statistics.median(sum(x) for x in times[s]),
           statistics.median(x[0] for x in times[s]), statistics.median(x[1] for x in times[s])] for s in times}
for name, k in (("iteration", 0),) + ((("rollout", 1), ("update", 2)) if not offpolicy else ()):
    print(f"{name:9s}  TorchScript {1e3 * med[True][k]:7.1f} ms   Python {1e3 * med[False][k]:7.1f} ms   "
          f"Python / TorchScript {med[False][k] / med[True][k]:.3f}")
