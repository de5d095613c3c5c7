"""The networks' tanh as 2σ(2x) - 1 against torch.tanh (docs/engineering.md, "The tanh through the
sigmoid"): first each op alone on one torch thread, at the shapes of a hidden layer's output in the
learners (ns an element, medians of 50 calls), and how far each tanh is from float64's; then, with a
learner's name, whole iterations of that learner with `tanh = "torch"` and `tanh = "sigmoid"`,
alternated in one process (one thread, medians of 10; `--threads 2`: two, as `tirelay train --threads 2`
runs them, update lanes in processes for the two MAPPOs); with `--profile` too, torch's profiler's top
ops over 3 iterations with torch.tanh and tanh's share of them. The machine's speed drifts: run it twice.

    python docs/benchmarks/tanh_speed.py
    python docs/benchmarks/tanh_speed.py mappo          # or mixgreedy, masac, maddpg
    python docs/benchmarks/tanh_speed.py masac --threads 2
    python docs/benchmarks/tanh_speed.py masac --profile
"""
import platform
import statistics
import sys
import time
import timeit

import torch

from tirelay import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.allocator import keep_freed_memory
from tirelay.train.config import OFFPOLICY_ALGOS, TrainConfig
from tirelay.train.networks.nets import activate_
from tirelay.train.runner import thread_plan


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown CPU"


def median_s(fn, calls: int = 50) -> float:
    timeit.repeat(fn, number=1, repeat=5)  # warm-up
    return statistics.median(timeit.repeat(fn, number=1, repeat=calls))


def ops() -> None:
    print(f"{cpu_name()}, torch {torch.__version__} ({torch.backends.cpu.get_cpu_capability()}), one thread")
    for shape, where in (((3, 2048, 64), "a MAPPO lane's part: 3 actors x 2,048 rows x 64"),
                         ((3, 1024, 64), "MASAC's and MADDPG's actors: 3 x 1,024 x 64")):
        x = torch.randn(shape)
        y = x.clone()
        n = x.numel()
        cases = {"torch.tanh_ (in place)": lambda: torch.tanh_(y.copy_(x)),
                 "2σ(2x) - 1 (in place)": lambda: activate_(y.copy_(x), "tanh"),
                 "torch.sigmoid_ alone": lambda: torch.sigmoid_(y.copy_(x)),
                 "torch.exp_ alone": lambda: torch.exp_(y.copy_(x)),
                 "the copy every case starts with": lambda: y.copy_(x)}
        print(f"\n{where}:")
        for name, fn in cases.items():
            print(f"  {name:32s} {median_s(fn) / n * 1e9:6.2f} ns an element")
    x = torch.linspace(-20.0, 20.0, 2_000_001)
    exact = torch.tanh(x.double())
    for name, y in (("torch.tanh", torch.tanh(x)), ("2σ(2x) - 1", activate_(x.clone(), "tanh"))):
        print(f"{name:11s} largest error against float64 on [-20, 20]: {(y.double() - exact).abs().max().item():.1e}")


def profile(learner) -> None:
    from torch.profiler import profile as torch_profile

    with torch_profile() as prof:
        for _ in range(3):
            learner.iterate()
    rows = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in rows)
    print("torch's profiler, 3 iterations with torch.tanh (self CPU time):")
    for e in rows[:8]:
        print(f"  {e.key:28s} {e.self_cpu_time_total / total:6.1%}  {e.count:6d} calls  "
              f"{e.self_cpu_time_total / e.count:8.1f} µs a call")
    tanh = sum(e.self_cpu_time_total for e in rows if e.key in ("aten::tanh", "aten::tanh_"))
    print(f"  tanh's share: {tanh / total:.1%}")


def iterations(algo: str, threads: int, with_profile: bool) -> None:
    env = RelayConfig()
    offpolicy = {"warmup_steps": 0} if algo in OFFPOLICY_ALGOS else {}
    configs = {kind: TrainConfig.from_dict({"algo": algo, "seeds": 1, "tanh": kind, "threads": threads, **offpolicy})
               for kind in ("torch", "sigmoid")}
    _, lanes = thread_plan(configs["torch"])  # process-wide thread settings, as a training run makes them
    learners = {kind: make_learner(env, tc, lanes=lanes) for kind, tc in configs.items()}
    times = {kind: [] for kind in learners}
    for learner in learners.values():
        learner.iterate()
    if with_profile:
        profile(learners["torch"])
    for _ in range(10):
        for kind, learner in learners.items():
            t0 = time.perf_counter()
            learner.iterate()
            times[kind].append((time.perf_counter() - t0) * 1e3)
    for learner in learners.values():
        learner.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{algo}, an iteration on {threads} thread(s) ({cpu_name()}): torch.tanh {med['torch']:.1f} ms, 2σ(2x) - 1 "
          f"{med['sigmoid']:.1f} ms (medians of 10, alternated): {med['torch'] / med['sigmoid']:.2f}x")


if __name__ == "__main__":
    args = sys.argv[1:]
    threads = int(args[args.index("--threads") + 1]) if "--threads" in args else 1
    if args and not args[0].startswith("--"):
        iterations(args[0], threads, "--profile" in args)
    else:
        torch.set_num_threads(1)
        keep_freed_memory()
        ops()
