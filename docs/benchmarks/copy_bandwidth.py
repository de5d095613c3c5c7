"""Memory bandwidth of one core, and of two at once: torch copies of 67 MB arrays on one thread in
one process, then in two processes side by side (docs/engineering.md, "Lanes in processes").

    python docs/benchmarks/copy_bandwidth.py
"""
import subprocess
import sys
import time

import torch

if len(sys.argv) > 1:  # one copier: print its GB/s (read + write)
    torch.set_num_threads(1)
    x = torch.randn(16 << 20)
    y = torch.empty_like(x)
    t0, n = time.perf_counter(), 0
    while time.perf_counter() - t0 < 4.0:
        y.copy_(x)
        n += 1
    print(f"{n * x.numel() * 8 / (time.perf_counter() - t0) / 1e9:.1f}")
    sys.exit()
run = [sys.executable, __file__, "copy"]
alone = subprocess.run(run, capture_output=True, text=True, check=True).stdout.split()[0]
pair = [subprocess.Popen(run, stdout=subprocess.PIPE, text=True) for _ in range(2)]
both = [p.communicate()[0].split()[0] for p in pair]
print(f"one process: {alone} GB/s; two at once: {both[0]} and {both[1]} GB/s")
