"""What the trainer's divergence check costs per iteration (docs/training.md, "What survives
what"): `check_finite` (train/divergence.py) against one `learner.iterate()`, MAPPO with 4
replicas and MASAC with 2 (no warm-up, so it updates), default sizes, one torch thread:

    TIRELAY_THREADS=1 python docs/examples/divergence_check_cost.py     # ~1 minute
"""
import time

import torch

from tirelay.config import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.config import TrainConfig
from tirelay.train.divergence import check_finite

torch.set_num_threads(1)
for algo, seeds in (("mappo", 4), ("masac", 2)):
    extra = {"warmup_steps": 0} if algo == "masac" else {}
    tc = TrainConfig(algo=algo, seeds=seeds, steps=10**7, **extra)
    learner = make_learner(RelayConfig(), tc)
    iterations, t_iterate, t_check = 3, 0.0, 0.0
    for _ in range(iterations):
        t0 = time.perf_counter()
        m = learner.iterate()
        t_iterate += time.perf_counter() - t0
        metrics = {k: [float(x) for x in v.tolist()] for k, v in m.items()}  # as the trainer reads them
        t0 = time.perf_counter()
        for _ in range(100):
            check_finite(learner, metrics)
        t_check += (time.perf_counter() - t0) / 100
    n = sum(p.numel() for params in learner.watched().values() for p in params)
    print(f"{algo} seeds={seeds} worlds={tc.worlds}: iteration {t_iterate / iterations * 1e3:.1f} ms, check_finite "
          f"{t_check / iterations * 1e6:.0f} us ({n:,} parameters) = {t_check / t_iterate * 100:.3f}% of an iteration")
