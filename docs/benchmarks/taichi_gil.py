"""Does a Taichi kernel launch release Python's lock? A Python thread counts while the main thread
runs one long kernel; it counts at its usual pace only if the launch lets it run (docs/engineering.md,
"Lanes in processes": why lanes on threads wait while one of them steps the simulator).

    python docs/benchmarks/taichi_gil.py
"""
import threading
import time

from tirelay.kernels.runtime import ensure_taichi

ti = ensure_taichi()
x = ti.field(ti.f32, shape=1 << 18)


@ti.kernel
def heavy(n: ti.i32):
    for i in x:
        s = 0.0
        for k in range(n):
            s += ti.sin(s + k)
        x[i] = ti.cast(s, ti.f32)


heavy(1)
t0 = time.perf_counter()
heavy(400)
alone = time.perf_counter() - t0
count, stop = [0], [False]


def spin() -> None:
    while not stop[0]:
        count[0] += 1


thread = threading.Thread(target=spin)
thread.start()
time.sleep(0.5)
c0, t0 = count[0], time.perf_counter()
time.sleep(1.0)
idle_rate = (count[0] - c0) / (time.perf_counter() - t0)
c0, t0 = count[0], time.perf_counter()
heavy(400)
launch_s = time.perf_counter() - t0
during_rate = (count[0] - c0) / launch_s
stop[0] = True
thread.join()
print(f"kernel {alone:.2f} s alone, {launch_s:.2f} s beside the thread; the thread counted {idle_rate:,.0f}/s "
      f"beside sleep and {during_rate:,.0f}/s during the launch ({100 * during_rate / idle_rate:.1f}%)")
