"""What a run leaves behind: metrics.csv (one row per iteration per replica), optional
TensorBoard events, and learning_curve.png."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from tirelay.io import append_text, atomic_save_png, atomic_write_text
from tirelay.train.eval_curve import CURVE_COLUMNS
from tirelay.train.learners.mappo import LEARN_COLUMNS
from tirelay.train.learners.population import EPISODE_COLUMNS
from tirelay.train.learners.offpolicy import OFFPOLICY_COLUMNS

METRIC_COLUMNS = (*EPISODE_COLUMNS, *LEARN_COLUMNS, *OFFPOLICY_COLUMNS, *CURVE_COLUMNS)  # empty where an algo has no such number
COLUMNS = ("iteration", "seed", "env_steps", "wall_s", "sps", *METRIC_COLUMNS)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


class MetricsLog:
    """Appends rows to `metrics.csv`; on resume, drops rows past the checkpoint's iteration
    (a killed run may have logged iterations its last checkpoint does not hold).

    With `tensorboard`, the same numbers go to TensorBoard events in run_dir/tensorboard,
    at step = env_steps (world-steps per replica): every metric column as `seed{S}/{column}`,
    `iteration`, `wall_s` and `sps` per iteration, `config` (the run's config.toml) as text,
    and `learning_curve` as an image when the run ends (`image`). On resume, events past the
    checkpoint (`resume_env_steps`) are purged, as the CSV rows are."""

    def __init__(self, run_dir: Path, resume_iteration: int | None = None, tensorboard: bool = False,
                 resume_env_steps: int | None = None, config_text: str = "") -> None:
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
        self.tb = None
        if tensorboard:
            purge = None if resume_env_steps is None else resume_env_steps + 1
            self.tb = open_tensorboard(run_dir, purge)
            if config_text:
                self.tb.add_text("config", "```toml\n" + config_text + "\n```", resume_env_steps or 0)

    def write(self, iteration: int, seeds: list[int], env_steps: int, wall_s: float, sps: float,
              metrics: dict[str, list[float]]) -> None:
        metrics = {**{k: [math.nan] * len(seeds) for k in METRIC_COLUMNS}, **metrics}
        lines = []
        for s, seed in enumerate(seeds):
            row = {"iteration": iteration, "seed": seed, "env_steps": env_steps, "wall_s": wall_s, "sps": sps}
            row.update({k: metrics[k][s] for k in METRIC_COLUMNS})
            lines.append(",".join(_fmt(row[k]) for k in COLUMNS))
        append_text(self.path, "\n".join(lines) + "\n")  # whole rows or none
        if self.tb is not None:
            for s, seed in enumerate(seeds):
                for k in METRIC_COLUMNS:
                    v = metrics[k][s]
                    if not math.isnan(v):
                        self.tb.add_scalar(f"seed{seed}/{k}", v, env_steps)
            self.tb.add_scalar("iteration", iteration, env_steps)
            self.tb.add_scalar("wall_s", wall_s, env_steps)
            self.tb.add_scalar("sps", sps, env_steps)
            self.tb.flush()

    def image(self, tag: str, png: Path, step: int) -> None:
        """A PNG the run wrote (learning_curve.png) as a TensorBoard image, if TensorBoard is on."""
        if self.tb is not None:
            import cv2

            bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
            self.tb.add_image(tag, bgr[:, :, ::-1].copy(), step, dataformats="HWC")
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def open_tensorboard(run_dir: Path, purge_step: int | None = None):
    try:
        import tensorboard  # noqa: F401
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ValueError("--tensorboard needs the tensorboard package, which is not installed "
                         "(pip install tensorboard), or leave --tensorboard off: metrics.csv has the same "
                         "numbers") from None
    return SummaryWriter(str(Path(run_dir) / "tensorboard"), purge_step=purge_step)


def read_metrics(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def last_logged_return(path: Path) -> float:
    """The mean training return over replicas of the last iteration in metrics.csv `path` that finished
    episodes (what a resumed run's progress bar starts from); NaN if none did or there is no file."""
    try:
        rows = read_metrics(path)
    except OSError:
        return math.nan
    last: dict[str, list[float]] = {}
    for r in rows:
        if r.get("return_mean"):
            last.setdefault(r["iteration"], []).append(float(r["return_mean"]))
    if not last:
        return math.nan
    values = last[max(last, key=int)]
    return sum(values) / len(values)


def _cohort_steps(run_dir: Path) -> int:
    """World-steps per replica in which every world finishes at least one episode (max_steps x worlds),
    from the run's config.toml; 0 if it cannot be read."""
    try:
        from tirelay.train.config import read_run_config

        env, train = read_run_config(run_dir / "config.toml")
        return env.max_steps * int(train.get("worlds", 0))
    except (OSError, ValueError, KeyError, TypeError):
        return 0


def training_curve(rows: list[dict[str, str]], window: int) -> dict[int, dict[int, float]]:
    """{seed: {env_steps: return}}: the training return as the episode-weighted mean over windows of
    `window` world-steps. All worlds start together, so an iteration holds either a whole cohort of
    episodes or a handful that ended early (every UAV's battery empty) with low returns; a point per
    iteration would plot those handfuls as dips that are no change of the policy."""
    acc: dict[int, dict[int, list[float]]] = {}
    for r in rows:
        if not r.get("return_mean") or not r.get("episodes"):
            continue
        steps, n = int(r["env_steps"]), float(r["episodes"])
        b = (steps - 1) // window if window > 0 else steps
        cell = acc.setdefault(int(r["seed"]), {}).setdefault(b, [0.0, 0.0, 0])
        cell[0] += float(r["return_mean"]) * n
        cell[1] += n
        cell[2] = max(cell[2], steps)
    return {seed: {c[2]: c[0] / c[1] for c in bins.values() if c[1] > 0} for seed, bins in acc.items()}


def plot_learning_curve(run_dir: Path, title: str = "") -> Path:
    """learning_curve.png vs env steps, per seed and their mean: the training return (episodes finished
    in each window of max_steps x worlds world-steps, exploration included; `training_curve`) and, where
    logged, the deterministic evaluation return (eval_return)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(Path(run_dir) / "metrics.csv")
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    drawn = False
    curves = {"return_mean": training_curve(rows, _cohort_steps(Path(run_dir))), "eval_return": {}}
    for r in rows:
        if r.get("eval_return"):
            curves["eval_return"].setdefault(int(r["seed"]), {})[int(r["env_steps"])] = float(r["eval_return"])
    for column, what, style in (("return_mean", "training", "-"), ("eval_return", "evaluation", "--")):
        by_seed = curves[column]
        color = "black" if column == "return_mean" else "tab:red"
        for seed, pts in sorted(by_seed.items()):
            xs = sorted(pts)
            alone = dict(lw=2.2, color=color) if len(by_seed) == 1 else dict(lw=1, alpha=0.4)
            ax.plot(xs, [pts[x] for x in xs], style, label=f"{what}, seed {seed}", **alone)
        if by_seed:
            drawn = True
            common = sorted(set.intersection(*(set(p) for p in by_seed.values())))
            if common and len(by_seed) > 1:  # one seed: its own line is the curve
                ax.plot(common, [sum(p[x] for p in by_seed.values()) / len(by_seed) for x in common], style,
                        lw=2.2, color=color, label=f"{what}, mean of {len(by_seed)} seeds")
    ax.set_xlabel("env steps (world-steps per replica)")
    ax.set_ylabel("episode return")
    ax.set_title(title or Path(run_dir).name)
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(run_dir) / "learning_curve.png"
    atomic_save_png(fig, out)
    plt.close(fig)
    return out
