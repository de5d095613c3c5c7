"""The budget-scaling figure of docs/RESULTS.md: each learner's evaluated return against its
training budget, from the scaling sweep's result files (docs/results/scaling-full/*.json), with
the heuristic, hover and random policies evaluated here on the same 1000 fresh worlds (the
sweep's evaluation seed) and drawn as lines.

    python docs/benchmarks/budget_scaling_plot.py     # writes docs/results/scaling-full.png
"""
import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from tirelay import RelayConfig  # noqa: E402
from tirelay.policies import make_policy  # noqa: E402
from tirelay.train.evaluate import evaluate  # noqa: E402

HERE = Path(__file__).resolve().parents[1] / "results"
LABELS = {"mappo": "MAPPO", "mixgreedy": "Mix-Greedy MAPPO", "masac": "MASAC", "maddpg": "MADDPG"}

points = defaultdict(list)  # algo -> [(steps, mean, ci95)]
episodes = seed = None
for path in sorted((HERE / "scaling-full").glob("*.json")):
    result = json.loads(path.read_text())
    ev = result["evaluation"]
    episodes, seed = ev["episodes"], ev["seed"]
    ret = ev["settings"][0]["across"]["return"]
    points[result["params"]["algo"]].append((result["params"]["steps"], ret["mean"], ret["ci95"]))

cfg = RelayConfig()
lines = {name: evaluate(cfg, lambda s, n=name: make_policy(n, cfg, seed=s), episodes, seed).summary()["return"]["mean"]
         for name in ("heuristic", "hover", "random")}

fig, ax = plt.subplots(figsize=(7, 4.2))
for algo, label in LABELS.items():
    pts = sorted(points.get(algo, []))
    if pts:
        xs, ys, es = zip(*pts)
        ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=f"{label} (3 seeds, 95% CI)")
        print(label, ", ".join(f"{x:.0e}: {y:.1f} ± {e:.1f}" for x, y, e in pts))
for (name, value), style in zip(lines.items(), ("--", ":", "-.")):
    ax.axhline(value, color="k", ls=style, lw=1, label=f"{name} {value:.1f}")
    print(name, f"{value:.1f}")
ax.set_xscale("log")
ax.set_xlabel("training budget, world-steps per seed")
ax.set_ylabel(f"evaluated return ({episodes} fresh episodes, deterministic)")
ax.set_title("Budget scaling on the default scenario (tirelay sweep scaling --budget full)")
ax.grid(alpha=0.3)
ax.legend(fontsize=8, loc="lower right")
fig.tight_layout()
out = HERE / "scaling-full.png"
fig.savefig(out, dpi=110)
print(f"wrote {out}")
