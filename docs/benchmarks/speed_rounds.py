"""Interleaved rounds of `train_speed.py` under an old checkout and this one, and the table of their
ratios (docs/engineering.md, issue 14's end-to-end figures). Each round runs every setting once under
each checkout, old first; the machine's speed drifts, so only a round's own ratio compares:

    python docs/benchmarks/speed_rounds.py /path/to/2d57933-checkout 4 results.csv      # ~15 minutes
    python docs/benchmarks/speed_rounds.py /path/to/2d57933-checkout 4 more.csv mappo mixgreedy masac maddpg
    python docs/benchmarks/speed_rounds.py --table results.csv more.csv                # the table again
    python docs/benchmarks/speed_rounds.py --old-threads 2 /path/to/newer-checkout 4 ab.csv mappo masac

The old checkout runs on one torch thread (2d57933's default; `--old-threads 2` for a checkout that
has the lanes too), this one on two: update lanes for MAPPO and Mix-Greedy MAPPO, intra-op threads
for MASAC and MADDPG. Settings: the defaults of each
learner and, for the two MAPPOs, 1024 worlds x 64 steps x 5 epochs x 4 minibatches. Run it with
the machine otherwise idle, from a directory outside both checkouts (e.g. /tmp): this checkout is
the installed editable package, the old one is put first on PYTHONPATH, so it needs the links the
installed package's `package-dir` mapping stands for (in the old checkout: `ln -s ../kernels
tirelay/kernels; ln -s ../train tirelay/train`). Rows are appended to OUT.csv as each run finishes
(an interrupted run keeps its rounds; give each run its own file: round numbers start at 1 again).
"""
import collections
import csv
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
BIG = ["worlds=1024", "rollout_steps=64", "epochs=5", "minibatches=4"]
SETTINGS = {"mappo": ("mappo", []), "mappo-1024": ("mappo", BIG), "mixgreedy": ("mixgreedy", []),
            "mixgreedy-1024": ("mixgreedy", BIG), "masac": ("masac", []), "maddpg": ("maddpg", [])}
# configuration: (old checkout?, threads, extra train fields)
CONFIGS = {"old": (True, 1, []), "new": (False, 2, [])}


def speed(checkout: Path | None, algo: str, threads: int, fields: list[str]) -> int:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)  # this checkout: the installed (editable) package
    if checkout is not None:
        env["PYTHONPATH"] = str(checkout)
    out = subprocess.run([sys.executable, str(HERE / "train_speed.py"), algo, str(threads), *fields], env=env,
                         capture_output=True, text=True, check=True).stdout
    return int(out.split()[-1])


def read_rounds(paths: list[str], column: str, configs: dict) -> dict[str, list[dict[str, int]]]:
    """{setting: [{configuration: world-steps/s} for each round that ran every configuration]}."""
    rounds = collections.defaultdict(dict)
    for path in paths:
        for row in csv.DictReader(open(path)):
            rounds[(row["setting"], row["round"], path)][row[column]] = int(row["world_steps_per_s"])
    by = collections.defaultdict(list)
    for (setting, _, _), v in rounds.items():
        if len(v) == len(configs):
            by[setting].append(v)
    return by


def table(paths: list[str]) -> None:
    by = read_rounds(paths, "checkout", CONFIGS)
    print("| learner, setting | rounds | old checkout | this one, 2 threads | new / old (median, range) |")
    print("|---|---|---|---|---|")
    for setting in [s for s in SETTINGS if s in by]:
        vs = by[setting]
        ratios = [v["new"] / v["old"] for v in vs]
        print(f"| {setting} | {len(vs)} | {statistics.median(v['old'] for v in vs):,.0f} | "
              f"{statistics.median(v['new'] for v in vs):,.0f} | {statistics.median(ratios):.2f}x "
              f"({min(ratios):.2f}-{max(ratios):.2f}) |")


def rounds_main(settings: dict, configs: dict, column: str, table) -> None:
    """The command line of the rounds scripts: `OLD_CHECKOUT ROUNDS OUT.csv [settings]` runs the rounds
    (each setting once in each configuration, a fresh process each, appended to OUT.csv as they finish;
    `--old-threads N` first: the old checkout's configurations on N threads), `--table CSV...` prints
    `table` of finished files."""
    args = sys.argv[1:]
    if args[0] == "--table":
        table(args[1:])
        return
    if args[0] == "--old-threads":  # the old checkout's configurations on this many threads
        configs = {k: (True, int(args[1]), extra) if is_old else (is_old, t, extra)
                   for k, (is_old, t, extra) in configs.items()}
        args = args[2:]
    old, n_rounds, out = Path(args[0]), int(args[1]), Path(args[2])
    chosen = args[3:] or list(settings)
    unknown = [s for s in chosen if s not in settings]
    if unknown:
        sys.exit(f"unknown settings {unknown}; choose from {list(settings)}")
    new_file = not out.exists()
    with open(out, "a", newline="") as f:
        writer = csv.writer(f)
        if new_file:
            writer.writerow(["round", "setting", column, "world_steps_per_s", "time"])
        for r in range(1, n_rounds + 1):
            for name in chosen:
                algo, fields = settings[name]
                for label, (is_old, threads, extra) in configs.items():
                    v = speed(old if is_old else None, algo, threads, fields + extra)
                    writer.writerow([r, name, label, v, time.strftime("%H:%M:%S")])
                    f.flush()
                    print(f"round {r} {name} {label}: {v:,} world-steps/s", flush=True)
    table([str(out)])


if __name__ == "__main__":
    rounds_main(SETTINGS, CONFIGS, "checkout", table)
