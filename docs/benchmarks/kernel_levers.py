"""Levers for the step at 4096 worlds (issue 15), measured rather than assumed (docs/engineering.md).

1. A step specialised per config: the int parameter block (dims, offsets, modes) as compile-time
   constants, so every inner loop has a constant trip count and no offset is read at run time.
   Checked to give the same buffers bit for bit as the env's own step, then timed interleaved.
2. SIMD: does Taichi's CPU backend vectorise across loop iterations? The natural log of 2^20
   float64 values with Taichi's log, with a polynomial log (only +, *, / and bit casts, which a
   vectoriser could pack), the same unrolled over 8 lanes, against numpy's and torch's vectorised
   log, in ns per value on one thread.

    python docs/benchmarks/kernel_levers.py            # 4096 worlds
    python docs/benchmarks/kernel_levers.py 65536
"""
import sys
import time

import numpy as np
import torch

from tirelay import RelayConfig
from tirelay.bench import fixed_actions
from tirelay.env import RelayEnv
from tirelay.kernels import world
from tirelay.kernels.layout import IP
from tirelay.kernels.runtime import ti

W = int(sys.argv[1]) if len(sys.argv) > 1 else 4096
torch.set_num_threads(1)


@ti.kernel
def step_const(f: ti.types.ndarray(), i: ti.types.ndarray(), b: ti.types.ndarray(), ipc: ti.template()):
    """world.step_kernel with `ipc` (a tuple of ints: the int parameter block) in place of the block."""
    for w in range(i[IP["W"]]):
        world.step_world(w, f, i, f, b, i, ipc, world.ALL_PHASES)


def p10(f, n: int) -> float:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return sorted(ts)[len(ts) // 10]


cfg = RelayConfig()
plain, const = RelayEnv(cfg, W, seed=0), RelayEnv(cfg, W, seed=0)
acts = fixed_actions(cfg, W)
ipc = tuple(int(v) for v in const.layout.int_params())
args = tuple(const._buf[k] for k in "fib")
t0 = time.perf_counter()


def step_specialised():
    const._take_actions(acts)
    step_const(*args, ipc)


step_specialised()
print(f"specialised step compiled in {time.perf_counter() - t0:.1f} s")
for _ in range(299):  # 300 steps: autoresets included (max_steps 200)
    plain.step(acts)
    step_specialised()
plain.step(acts)
same = all(torch.equal(plain._buf[k], const._buf[k]) for k in "fib")
print(f"after 300 steps the specialised step's buffers equal the env's: {same}")
rounds = {"env.step (one kernel for every config)": lambda: plain.step(acts), "specialised per config": step_specialised}
res = {k: [] for k in rounds}
for _ in range(5):
    for k, f in rounds.items():
        res[k].append(p10(f, 100))
for k, ts in res.items():
    print(f"{W} worlds, {k:40s} {sorted(ts)[2] * 1e3:.3f} ms (10th-percentile step, median of 5 rounds)")

# ---- 2. SIMD across iterations
n = 1 << 20
x = np.random.default_rng(0).random(n) + 0.5
out = np.zeros(n)


@ti.func
def poly_log(v):
    """log v for v > 0 from the exponent bits and an atanh series in (m - 1) / (m + 1), m in [1, 2)."""
    bits = ti.bit_cast(v, ti.u64)
    e = ti.cast((bits >> ti.u64(52)) & ti.u64(0x7FF), ti.i64) - 1023
    m = ti.bit_cast((bits & ti.u64(0x000FFFFFFFFFFFFF)) | ti.u64(0x3FF0000000000000), ti.f64)
    t = (m - 1.0) / (m + 1.0)
    t2 = t * t
    s = 1.0 + t2 * (1.0 / 3 + t2 * (1.0 / 5 + t2 * (1.0 / 7 + t2 * (1.0 / 9 + t2 * (1.0 / 11 + t2 / 13)))))
    return ti.cast(e, ti.f64) * 0.6931471805599453 + 2.0 * t * s


@ti.kernel
def log_libm(x: ti.types.ndarray(), o: ti.types.ndarray()):
    for k in range(x.shape[0]):
        o[k] = ti.log(x[k])


@ti.kernel
def log_poly(x: ti.types.ndarray(), o: ti.types.ndarray()):
    for k in range(x.shape[0]):
        o[k] = poly_log(x[k])


@ti.kernel
def log_poly8(x: ti.types.ndarray(), o: ti.types.ndarray()):
    for k in range(x.shape[0] // 8):
        for lane in ti.static(range(8)):
            o[8 * k + lane] = poly_log(x[8 * k + lane])


xt = torch.from_numpy(x)
ways = {"Taichi ti.log": lambda: log_libm(x, out), "Taichi polynomial log": lambda: log_poly(x, out),
        "Taichi polynomial, 8 lanes unrolled": lambda: log_poly8(x, out), "numpy log": lambda: np.log(x),
        "torch log (1 thread)": lambda: torch.log(xt)}
threads = ti.lang.impl.current_cfg().cpu_max_num_threads
for k, f in ways.items():
    f()
    per = min(p10(f, 10) for _ in range(3)) / n * 1e9
    per_core = per * (threads if k.startswith("Taichi") else 1)
    print(f"{k:38s} {per_core:5.2f} ns per value per core")
