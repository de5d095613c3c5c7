"""Welch's test between two sweeps' results, learner by learner (docs/engineering.md: the sigmoid tanh and
the threads against the one-thread torch.tanh runs): each run's per-seed mean evaluated returns, their
means, and Welch's t-test from `tirelay.train.experiments.stats.compare`.

    python docs/benchmarks/welch_results.py docs/results/fast-full docs/results/scaling-full --steps 3000000

A run of the first folder is paired with the run of the second that has the same algo (and, with
`--steps`, that many steps in its parameters, for sweeps with a steps grid).
"""
import argparse
import json
from pathlib import Path

from tirelay.train.experiments.stats import compare


def results(folder: Path):
    """(params, per-seed mean returns) of each sweep result in `folder` (a sweep's run folders, or the
    result files copied into docs/results/)."""
    for path in sorted(folder.glob("*.json")) + sorted(folder.glob("*/result.json")):
        result = json.loads(path.read_text())
        if result.get("format") == "tirelay-sweep-result":  # not sweep.json
            replicas = result["evaluation"]["settings"][0]["per_replica"]
            yield result["params"], [r["return"]["mean"] for r in replicas]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("new", type=Path, help="the sweep folder (or results folder) to test")
    p.add_argument("base", type=Path, help="the one to compare it with")
    p.add_argument("--steps", type=int, help="pair with the base's runs of this many steps")
    args = p.parse_args()
    base = {}
    for params, returns in results(args.base):
        if args.steps is None or params.get("steps") == args.steps:
            base[params["algo"]] = returns
    print("| learner | new: mean (per seed) | base: mean (per seed) | difference (Welch 95% CI) | Welch t (df) | p |")
    print("|---|---|---|---|---|---|")
    for params, new in results(args.new):
        if params["algo"] not in base:
            continue
        old = base[params["algo"]]
        c = compare(new, old)
        show = lambda xs: f"{sum(xs) / len(xs):.2f} ({', '.join(f'{x:.2f}' for x in xs)})"
        print(f"| {params['algo']} | {show(new)} | {show(old)} | {c['diff']:+.2f} ({c['welch_lo']:+.2f}, {c['welch_hi']:+.2f}) | "
              f"{c['welch_t']:.2f} ({c['welch_df']:.1f}) | {c['welch_p']:.2f} |")


if __name__ == "__main__":
    main()
