"""Per-step times of `RelayEnv.step`: the fastest, 10th-percentile and median single step.

A single step's time varies 2-3x on a shared VM; the fast percentiles are the stable figure
for comparing two commits side by side (run it under each commit's checkout, interleaved):

    python docs/benchmarks/step_time.py 4096              # default config, 4096 worlds
    python docs/benchmarks/step_time.py 1 channel=a2g     # one world, with --set style overrides
"""
import sys, time, torch
from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.bench import fixed_actions
W = int(sys.argv[1]); extra = sys.argv[2:]
cfg = RelayConfig().with_overrides(extra)
env = RelayEnv(cfg, W, seed=0); a = fixed_actions(cfg, W)
for _ in range(20): env.step(a)
ts = []
for _ in range(400 if W > 100 else 20000):
    t = time.perf_counter(); env.step(a); ts.append(time.perf_counter() - t)
ts.sort()
print(f"{ts[0]*1e6:.1f} {ts[len(ts)//10]*1e6:.1f} {ts[len(ts)//2]*1e6:.1f}")
