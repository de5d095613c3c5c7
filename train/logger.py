"""What a run leaves behind: metrics.csv (one row per iteration per replica), optional
TensorBoard events, and learning_curve.png."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from tirelay.io import atomic_save_png, atomic_write_text
from tirelay.train.learner import EPISODE_COLUMNS, LEARN_COLUMNS
from tirelay.train.offpolicy import OFFPOLICY_COLUMNS

METRIC_COLUMNS = (*EPISODE_COLUMNS, *LEARN_COLUMNS, *OFFPOLICY_COLUMNS)  # empty where an algo has no such number
COLUMNS = ("iteration", "seed", "env_steps", "wall_s", "sps", *METRIC_COLUMNS)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


class MetricsLog:
    """Appends rows to `metrics.csv`; on resume, drops rows past the checkpoint's iteration
    (a killed run may have logged iterations its last checkpoint does not hold)."""

    def __init__(self, run_dir: Path, resume_iteration: int | None = None, tensorboard: bool = False) -> None:
        self.path = Path(run_dir) / "metrics.csv"
        if resume_iteration is not None and self.path.exists():
            with open(self.path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= resume_iteration]
            buf = io.StringIO()
            w = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows({k: r.get(k, "") for k in COLUMNS} for r in rows)
            atomic_write_text(self.path, buf.getvalue())
        elif not self.path.exists() or resume_iteration is None:
            atomic_write_text(self.path, ",".join(COLUMNS) + "\n")
        self.tb = open_tensorboard(run_dir) if tensorboard else None

    def write(self, iteration: int, seeds: list[int], env_steps: int, wall_s: float, sps: float,
              metrics: dict[str, list[float]]) -> None:
        metrics = {**{k: [math.nan] * len(seeds) for k in METRIC_COLUMNS}, **metrics}
        lines = []
        for s, seed in enumerate(seeds):
            row = {"iteration": iteration, "seed": seed, "env_steps": env_steps, "wall_s": wall_s, "sps": sps}
            row.update({k: metrics[k][s] for k in METRIC_COLUMNS})
            lines.append(",".join(_fmt(row[k]) for k in COLUMNS))
        with open(self.path, "a") as f:
            f.write("\n".join(lines) + "\n")
        if self.tb is not None:
            for s, seed in enumerate(seeds):
                for k in METRIC_COLUMNS:
                    v = metrics[k][s]
                    if not math.isnan(v):
                        self.tb.add_scalar(f"seed{seed}/{k}", v, env_steps)
            self.tb.add_scalar("sps", sps, env_steps)
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def open_tensorboard(run_dir: Path):
    try:
        import tensorboard  # noqa: F401
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ValueError("--tensorboard needs the tensorboard package, which is not installed "
                         "(pip install tensorboard), or leave --tensorboard off: metrics.csv has the same "
                         "numbers") from None
    return SummaryWriter(str(Path(run_dir) / "tensorboard"))


def read_metrics(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_learning_curve(run_dir: Path, title: str = "") -> Path:
    """learning_curve.png: mean return of finished episodes vs env steps, per seed and their mean."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(Path(run_dir) / "metrics.csv")
    by_seed: dict[int, dict[int, float]] = {}
    for r in rows:
        if r["return_mean"]:
            by_seed.setdefault(int(r["seed"]), {})[int(r["env_steps"])] = float(r["return_mean"])
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for seed, pts in sorted(by_seed.items()):
        xs = sorted(pts)
        ax.plot(xs, [pts[x] for x in xs], lw=1, alpha=0.45, label=f"seed {seed}")
    if by_seed:
        common = sorted(set.intersection(*(set(p) for p in by_seed.values())))
        if common:
            ax.plot(common, [sum(p[x] for p in by_seed.values()) / len(by_seed) for x in common], lw=2.2,
                    color="black", label=f"mean of {len(by_seed)} seeds")
    ax.set_xlabel("env steps (world-steps per replica)")
    ax.set_ylabel("episode return")
    ax.set_title(title or Path(run_dir).name)
    ax.grid(alpha=0.3)
    if by_seed:
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(run_dir) / "learning_curve.png"
    atomic_save_png(fig, out)
    plt.close(fig)
    return out
