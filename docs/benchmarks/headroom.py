"""The headroom curve: the planner's return against its planning compute, paired with the heuristic.

    python docs/benchmarks/headroom.py default --episodes 256 --out docs/results/headroom/default.json
    python docs/benchmarks/headroom.py --table docs/results/headroom/*.json --plot docs/results/headroom/curve.png

For one scenario, evaluates the heuristic and the planner at each compute level (K candidates x
H steps x I iterations) on the same fresh worlds (`tirelay eval`'s seed), and prints a table: the
return with its 95% CI, the gain over the heuristic world by world (paired, 95% CI, p), the
simulated world-steps per real step and the wall time. Rows are appended to --out as each level
finishes, and levels already there are skipped, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from tirelay import RelayConfig
from tirelay.io import atomic_write_json
from tirelay.planner import PlannerPolicy, PlannerSettings
from tirelay.policies import HeuristicPolicy
from tirelay.rollout import paired_gain
from tirelay.train.evaluate import EVAL_SEED, evaluate

SCENARIOS = {
    "default": {},
    "paper": {"n_uavs": 5, "n_ground": 7},
    "two-uavs": {"n_uavs": 2, "n_ground": 5},
    "a2g-urban": {"channel": "a2g", "altitude_mode": "action", "environment": "urban"},
}
# (K, H, I): from a few dozen simulated world-steps per real step to a few thousand
LEVELS = [(4, 5, 1), (8, 10, 1), (16, 10, 1), (16, 10, 2), (32, 10, 2), (32, 20, 2), (64, 20, 2)]


def row_of(name: str, stats, base, wall: float, settings: PlannerSettings | None) -> dict:
    s = stats.summary()["return"]
    row = {"policy": name, "return": s["mean"], "ci95": s["ci95"], "episodes": s["n"], "wall_s": wall}
    if settings is not None:
        row.update(candidates=settings.candidates, horizon=settings.horizon, iterations=settings.iterations,
                   cost=settings.cost, gain=paired_gain(base, stats))
    return row


def table(paths: list[Path], plot: Path | None) -> None:
    """The markdown table of result files (one scenario each) and, with `plot`, the curve."""
    results = [json.loads(p.read_text()) for p in paths]
    print("| scenario | policy | simulated world-steps per step | return (95% CI) | over the heuristic, paired (95% CI) | p | wall (s) |")
    print("|---|---|---|---|---|---|---|")
    for res in results:
        for r in sorted(res["rows"], key=lambda r: r.get("cost", 0)):
            gain = r.get("gain")
            over = f"{gain['pct']:+.2f}% ± {gain['pct_ci95']:.2f}" if gain else ""
            p = (f"{gain['p']:.0e}" if gain["p"] > 0 else "< 1e-300") if gain else ""
            print(f"| {res['scenario']} | {r['policy']} | {r.get('cost', '-')} | {r['return']:.1f} ± {r['ci95']:.1f} | "
                  f"{over} | {p} | {r['wall_s']:.0f} |")
    if plot is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for res in results:
        rows = sorted((r for r in res["rows"] if "gain" in r), key=lambda r: r["cost"])
        ax.errorbar([r["cost"] for r in rows], [r["gain"]["pct"] for r in rows],
                    yerr=[r["gain"]["pct_ci95"] for r in rows], marker="o", capsize=3,
                    label=f"{res['scenario']} ({res['episodes']} episodes)")
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.axhline(5.0, color="grey", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_xlabel("simulated world-steps per world per real step (K x H x iterations)")
    ax.set_ylabel("return over the heuristic, same worlds (%)")
    ax.set_title("The planner's headroom above the heuristic")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plot, dpi=120)
    print(f"wrote {plot}")


def main() -> None:
    if "--table" in sys.argv:
        p = argparse.ArgumentParser()
        p.add_argument("--table", nargs="+", type=Path, required=True, help="result files to tabulate")
        p.add_argument("--plot", type=Path, help="also draw the curve to this PNG")
        args = p.parse_args()
        table(args.table, args.plot)
        return
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", choices=sorted(SCENARIOS))
    p.add_argument("--episodes", type=int, default=256)
    p.add_argument("--levels", default=",".join(f"{k}x{h}x{i}" for k, h, i in LEVELS),
                   help="compute levels KxHxI, comma-separated")
    p.add_argument("--out", type=Path, required=True, help="JSON file of the rows (resumed if present)")
    args = p.parse_args()
    torch.set_num_threads(1)  # the planner's heuristic on many small tensors: threads only contend here
    cfg = RelayConfig(**SCENARIOS[args.scenario])
    done = json.loads(args.out.read_text()) if args.out.exists() else {"scenario": args.scenario, "rows": []}
    if done.get("episodes", args.episodes) != args.episodes:
        raise SystemExit(f"{args.out} holds rows of {done['episodes']} episodes; use another --out")
    done.update(config=cfg.to_dict(), episodes=args.episodes, seed=EVAL_SEED)
    t0 = time.perf_counter()
    base = evaluate(cfg, lambda s: HeuristicPolicy(cfg), args.episodes, EVAL_SEED)
    heuristic_row = row_of("heuristic", base, base, time.perf_counter() - t0, None)
    rows = {r["policy"]: r for r in done["rows"]}
    rows["heuristic"] = heuristic_row
    for level in args.levels.split(","):
        k, h, i = (int(x) for x in level.split("x"))
        name = f"planner {k}x{h}x{i}"
        if name in rows:
            continue
        settings = PlannerSettings(candidates=k, horizon=h, iterations=i)
        t0 = time.perf_counter()
        stats = evaluate(cfg, lambda s: PlannerPolicy(cfg, seed=s, settings=settings), args.episodes, EVAL_SEED,
                         progress=True)
        rows[name] = row_of(name, stats, base, time.perf_counter() - t0, settings)
        done["rows"] = list(rows.values())
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.out, done)
        g = rows[name]["gain"]
        print(f"{args.scenario} {name}: {rows[name]['return']:.1f} ± {rows[name]['ci95']:.1f}, "
              f"{g['pct']:+.2f}% ± {g['pct_ci95']:.2f} over the heuristic ({heuristic_row['return']:.1f}), "
              f"p = {g['p']:.1g}, {rows[name]['wall_s']:.0f} s", flush=True)
    done["rows"] = list(rows.values())
    atomic_write_json(args.out, done)


if __name__ == "__main__":
    main()
