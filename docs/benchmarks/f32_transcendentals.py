"""What float32 would buy the step's arithmetic: a Taichi loop of log, exp, cos and sqrt over 2^20
values in float64 (the kernels' precision) and in float32 (docs/engineering.md).

    python docs/benchmarks/f32_transcendentals.py
"""
import time

import taichi as ti
import torch

ti.init(arch=ti.cpu, log_level=ti.WARN, offline_cache=True, fast_math=False)  # as tirelay.kernels.runtime
N = 1 << 20


@ti.kernel
def k64(x: ti.types.ndarray(dtype=ti.f64, ndim=1), y: ti.types.ndarray(dtype=ti.f64, ndim=1)):
    for i in range(x.shape[0]):
        v = x[i]
        y[i] = ti.log(v) + ti.exp(-v) + ti.cos(v * 6.28) + ti.sqrt(v)


@ti.kernel
def k32(x: ti.types.ndarray(dtype=ti.f32, ndim=1), y: ti.types.ndarray(dtype=ti.f32, ndim=1)):
    for i in range(x.shape[0]):
        v = x[i]
        y[i] = ti.log(v) + ti.exp(-v) + ti.cos(v * 6.28) + ti.sqrt(v)


def quartile_ms(f) -> float:
    for _ in range(3):
        f()
    ts = []
    for _ in range(20):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return sorted(ts)[5] * 1e3


x64 = torch.rand(N, dtype=torch.float64) + 0.1
x32, y64 = x64.float(), torch.empty_like(x64)
y32 = torch.empty_like(x32)
print(f"float64 {quartile_ms(lambda: k64(x64, y64)):.1f} ms, float32 {quartile_ms(lambda: k32(x32, y32)):.1f} ms "
      f"per {N} values (25th percentile of 20)")
