"""What the report reads from a sweep folder: per run, per seed, the numbers it shows.

Definitions (docs/sweeps.md, and the head of every report.md):

- **Average reward** (the headline, `eval`): per seed, the mean return of the final
  policy (deterministic: the Gaussian means) over the first episode of each of `episodes`
  fresh evaluation worlds (seeds unused in training, the same worlds for every seed and
  run); then the mean over seeds, with a Student-t 95% CI over seeds.
- **Training return** (`train`): per seed, the mean of the last LAST_FRACTION (at least
  one) of its training-curve points, a point being an iteration's mean return of the
  episodes that finished in it (metrics.csv `return_mean`; iterations where none finished
  have no point); then the mean over seeds.
- **Best training return** (`best`, the paper's "highest reward" of Fig. 6): per seed, the
  maximum of the smoothed training curve; then the mean over seeds.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tirelay.train.experiments.stats import mean_ci, smooth
from tirelay.train.experiments.sweep import RunPlan, SweepPlan
from tirelay.train.experiments.sweep_exec import load_plan, read_result
from tirelay.types import TERM_NAMES

LAST_FRACTION = 0.10
SMOOTH_WEIGHT = 0.8
EPS_FIELDS = ("eps", "eps_decay", "eps_min")


@dataclass
class RunData:
    plan: RunPlan
    curves: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # seed -> (steps, return)
    eps: tuple[np.ndarray, np.ndarray] | None = None  # (steps, ε) of the first seed
    result: dict | None = None

    @property
    def name(self) -> str:
        return self.plan.name

    @property
    def label(self) -> str:
        return self.plan.label

    @property
    def finished(self) -> bool:
        return self.result is not None

    @property
    def algo(self) -> str:
        return self.plan.train.get("algo", "")

    def eval_values(self, metric: str = "return", setting: int = 0) -> list[float]:
        """Per-seed means of `metric` in evaluation setting `setting` (0 = the run's own env)."""
        if not self.finished:
            return []
        s = self.result["evaluation"]["settings"][setting]
        return [float(r[metric]["mean"]) for r in s["per_replica"] if metric in r]  # older results lack newer metrics

    def builtin(self, setting: int = 0) -> dict[str, dict]:
        """The built-in policies evaluated on this run's worlds ([evaluate] builtin): name -> summary."""
        return self.eval_settings()[setting].get("builtin", {}) if self.finished else {}

    def eval_settings(self) -> list[dict]:
        return self.result["evaluation"]["settings"] if self.finished else []

    def eval_curve(self, key: str) -> list[tuple[float, dict[str, float]]]:
        """(value, mean_ci of the per-seed returns) for each [evaluate.at] setting of env field `key`."""
        return [(s["overrides"][key], mean_ci(self.eval_values("return", i)))
                for i, s in enumerate(self.eval_settings()) if list(s["overrides"]) == [key]]

    def train_values(self) -> list[float]:
        """Per-seed mean of the last LAST_FRACTION (at least one) of its training-return points."""
        return [float(y[-max(1, math.ceil(LAST_FRACTION * len(y))):].mean()) for _, y in self.curves.values()
                if len(y)]

    def best_values(self) -> list[float]:
        return [float(smooth(y, SMOOTH_WEIGHT).max()) for _, y in self.curves.values() if len(y)]


@dataclass
class SweepData:
    path: Path
    plan: SweepPlan
    runs: list[RunData]

    def settings(self) -> list[tuple[tuple, list[RunData]]]:
        """Runs grouped by their swept env fields, in plan order."""
        groups: dict[tuple, list[RunData]] = {}
        for r in self.runs:
            groups.setdefault(tuple(r.plan.setting.items()), []).append(r)
        return list(groups.items())

    def swept_env_keys(self) -> list[str]:
        keys: list[str] = []
        for r in self.runs:
            keys += [k for k in r.plan.setting if k not in keys]
        return keys

    def swept_eps_keys(self) -> list[str]:
        keys = []
        for k in EPS_FIELDS:
            vals = {r.plan.method.get(k) for r in self.runs if k in r.plan.method}
            if len(vals) > 1:
                keys.append(k)
        return keys

    def at_keys(self) -> list[str]:
        return list(self.plan.evaluate.get("at", {}))


def baseline_of(runs: list[RunData]) -> RunData | None:
    """MAPPO (ε = 0) in a group of runs of one setting, if it has a finished one."""
    for r in runs:
        if r.algo == "mappo" and r.finished:
            return r
    return None


def read_curves(run_dir: Path) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], tuple | None]:
    p = run_dir / "metrics.csv"
    if not p.exists():
        return {}, None
    pts: dict[int, list[tuple[int, float]]] = {}
    eps: dict[int, float] = {}
    first_seed = None
    with open(p, newline="") as f:
        for row in csv.DictReader(f):
            seed, x = int(row["seed"]), int(row["env_steps"])
            first_seed = seed if first_seed is None else first_seed
            if seed == first_seed and row.get("eps"):
                eps[x] = float(row["eps"])
            if row["return_mean"]:
                pts.setdefault(seed, []).append((x, float(row["return_mean"])))
    curves = {s: (np.array([a for a, _ in v], dtype=float), np.array([b for _, b in v])) for s, v in pts.items()}
    e = (np.array(sorted(eps), dtype=float), np.array([eps[k] for k in sorted(eps)])) if eps else None
    return curves, e


def load_sweep(path: str | Path) -> SweepData:
    path = Path(path)
    plan = load_plan(path)
    runs = []
    for rp in plan.runs:
        d = path / rp.name
        curves, eps = read_curves(d)
        runs.append(RunData(rp, curves, eps, read_result(d)))
    return SweepData(path, plan, runs)


def aligned(curves: dict[int, tuple[np.ndarray, np.ndarray]], weight: float = SMOOTH_WEIGHT):
    """(x, raw (S, X), smoothed (S, X)): every seed interpolated onto the union of their steps,
    over the range that all seeds cover."""
    series = [(x, y) for x, y in curves.values() if len(x)]
    if not series:
        return None
    lo = max(x[0] for x, _ in series)
    hi = min(x[-1] for x, _ in series)
    grid = np.unique(np.concatenate([x for x, _ in series]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    if len(grid) == 0:
        return None
    raw = np.stack([np.interp(grid, x, y) for x, y in series])
    sm = np.stack([np.interp(grid, x, smooth(y, weight)) for x, y in series])
    return grid, raw, sm


def term_values(run: RunData, setting: int = 0) -> dict[str, list[float]]:
    return {t: run.eval_values(t, setting) for t in TERM_NAMES}
