"""Does a change leave training bit for bit as it was? Train the four learners briefly under each
checkout, then compare their metrics.csv column for column (all but the timing columns):

    python docs/benchmarks/same_metrics.py train /tmp/new                            # this checkout
    PYTHONPATH=/path/to/old-checkout python docs/benchmarks/same_metrics.py train /tmp/old   # from /tmp
    python docs/benchmarks/same_metrics.py compare /tmp/old /tmp/new

Short runs (2 seeds; 40k world-steps for MAPPO and Mix-Greedy MAPPO, 12k for MASAC and MADDPG) end
before any episode does (200 steps per episode, 256 worlds); `--long` adds Mix-Greedy MAPPO at 120k
and MASAC at 60k, with 1,024 and 512 finished episodes. Extra arguments after the folder go to
`tirelay train` (e.g. `--threads 2` for update lanes).
"""
import csv
import subprocess
import sys
from pathlib import Path

RUNS = {"mappo": 40_000, "mixgreedy": 40_000, "masac": 12_000, "maddpg": 12_000}
LONG_RUNS = {"mixgreedy-long": 120_000, "masac-long": 60_000}
TIMING = {"wall_s", "sps"}


def train(out: Path, extra: list[str]) -> None:
    long = "--long" in extra
    extra = [a for a in extra if a != "--long"]
    for name, steps in {**RUNS, **(LONG_RUNS if long else {})}.items():
        cmd = [sys.executable, "-m", "tirelay.cli", "train", "--algo", name.removesuffix("-long"), "--steps",
               str(steps), "--seeds", "2", "--eval-every", "0", "--no-progress", "--out", str(out / name), *extra]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def compare(a: Path, b: Path) -> bool:
    same = True
    for run in sorted(p.name for p in a.iterdir() if (p / "metrics.csv").exists()):
        rows_a = list(csv.DictReader(open(a / run / "metrics.csv")))
        rows_b = list(csv.DictReader(open(b / run / "metrics.csv")))
        diff = [(i, k) for i, (x, y) in enumerate(zip(rows_a, rows_b)) for k in x if k not in TIMING and x[k] != y.get(k)]
        episodes = sum(float(r["episodes"]) for r in rows_a)
        ok = not diff and len(rows_a) == len(rows_b)
        same &= ok
        print(f"{run:15s} {len(rows_a)} rows, {episodes:.0f} finished episodes: "
              f"{'identical' if ok else f'differ, first at (row, column) {diff[:3]}'}")
    return same


if __name__ == "__main__":
    if sys.argv[1] == "train":
        train(Path(sys.argv[2]), sys.argv[3:])
    else:
        sys.exit(0 if compare(Path(sys.argv[2]), Path(sys.argv[3])) else 1)
