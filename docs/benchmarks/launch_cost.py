"""Where a one-world step's time goes at launch (docs/performance.md; kernels/launch.py):
Taichi's ordinary kernel call against the bound launch, and the action check in torch and numpy.

    python docs/benchmarks/launch_cost.py
"""
import time

import numpy as np
import torch

from tirelay import RelayConfig
from tirelay.bench import fixed_actions
from tirelay.env import RelayEnv
from tirelay.kernels import world


def tenth_percentile_us(f, n: int = 20000) -> float:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return sorted(ts)[n // 10] * 1e6


cfg = RelayConfig()
env = RelayEnv(cfg, 1, seed=0)
a = fixed_actions(cfg, 1)
for _ in range(50):
    env.step(a)
act = env._views["act"]
print(f"env.step (bound launch)                {tenth_percentile_us(lambda: env.step(a)):6.1f} µs")
print(f"  the bound launch alone               {tenth_percentile_us(env._step_launch):6.1f} µs")
print(f"  Taichi's ordinary call of the kernel {tenth_percentile_us(lambda: world.step_kernel(*env._args(), env._serial)):6.1f} µs")
print(f"  finite check, torch                  {tenth_percentile_us(lambda: bool(torch.isfinite(act).all())):6.1f} µs")
print(f"  finite check, numpy on a view        {tenth_percentile_us(lambda: bool(np.isfinite(env._act_np).all())):6.1f} µs")
