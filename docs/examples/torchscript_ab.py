"""What the TorchScript functions (train/networks/scripted.py) buy end to end, measured in one process:
whole training iterations (rollout + update) alternate between the scripted functions and the same
functions as plain Python (`python_only()`, what TIRELAY_TORCHSCRIPT=0 runs: the same ops, the same
bits), so both see the same machine moment by moment (docs/training.md, "One call per chunk of
work"):

    python docs/examples/torchscript_ab.py mappo 2                 # algo, threads (2 = update lanes)
    python docs/examples/torchscript_ab.py mixgreedy 2 worlds=1024 rollout_steps=64 epochs=5 minibatches=4

prints the median time of 40 iterations, of its rollout and of its update, each way, and their
ratios (Python / TorchScript: above 1 means TorchScript is faster).
"""
import statistics
import sys
import time

import torch

from tirelay import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.config import TrainConfig
from tirelay.train.networks.scripted import python_only
from tirelay.train.runner import thread_plan

algo, threads = sys.argv[1], int(sys.argv[2])
fields = {key: int(value) for key, value in (arg.split("=") for arg in sys.argv[3:])}
tc = TrainConfig.from_dict({"algo": algo, "seeds": 1, "threads": threads, **fields})
_, lanes = thread_plan(tc)
learner = make_learner(RelayConfig(), tc, lanes=lanes)
learner.iterate()  # warm-up: compiles the scripted functions, fills the allocator's pools
with python_only():
    learner.iterate()

ROUNDS = 40
times: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
for _ in range(ROUNDS):
    for scripted in (True, False):
        t0 = time.perf_counter()
        if scripted:
            learner.collect()
            t1 = time.perf_counter()
            learner.update()
        else:
            with python_only():
                learner.collect()
                t1 = time.perf_counter()
                learner.update()
        times[scripted].append((t1 - t0, time.perf_counter() - t1))

print(f"{algo}, {tc.worlds} worlds x {tc.rollout_steps} steps x {tc.epochs} epochs x {tc.minibatches} minibatches, "
      f"{lanes} lane(s), {ROUNDS} iterations each way, interleaved")
med = {s: [statistics.median(sum(x) for x in times[s]),
           statistics.median(x[0] for x in times[s]), statistics.median(x[1] for x in times[s])] for s in times}
for name, k in (("iteration", 0), ("rollout", 1), ("update", 2)):
    print(f"{name:9s}  TorchScript {1e3 * med[True][k]:7.1f} ms   Python {1e3 * med[False][k]:7.1f} ms   "
          f"Python / TorchScript {med[False][k] / med[True][k]:.3f}")
