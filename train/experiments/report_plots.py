"""The report's figures (matplotlib, Agg): each function draws one PNG and returns its path,
or None when the sweep's runs do not support that figure."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tirelay.io import atomic_save_png
from tirelay.train.experiments.report_data import SweepData, aligned
from tirelay.train.experiments.stats import decay_onset, mean_ci, t_quantile
from tirelay.train.experiments.naming import format_value, pretty
from tirelay.types import TERM_NAMES


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    atomic_save_png(fig, path)
    _plt().close(fig)
    return path


def _colors(labels: list[str]) -> dict[str, str]:
    cycle = [f"C{i}" for i in range(10)]
    return {lab: cycle[i % 10] for i, lab in enumerate(dict.fromkeys(labels))}


def _band(sm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and Student-t 95% half-width over seeds (rows) at every column."""
    mean = sm.mean(0)
    n = sm.shape[0]
    if n < 2:
        return mean, np.zeros_like(mean)
    return mean, t_quantile(n - 1) * sm.std(0, ddof=1) / math.sqrt(n)


def _setting_title(setting: tuple) -> str:
    return pretty(dict(setting)) if setting else ""


def learning_curves(data: SweepData, path: Path) -> Path | None:
    groups = [(s, [r for r in runs if r.curves]) for s, runs in data.settings()]
    groups = [(s, runs) for s, runs in groups if runs]
    if not groups:
        return None
    plt = _plt()
    cols = min(3, len(groups))
    rows = math.ceil(len(groups) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 3.9 * rows), dpi=110, squeeze=False)
    colors = _colors([r.label for r in data.runs])
    for ax, (setting, runs) in zip(axes.flat, groups):
        for r in runs:
            al = aligned(r.curves)
            if al is None:
                continue
            x, raw, sm = al
            c = colors[r.label]
            ax.plot(x, raw.mean(0), ls=":", lw=0.8, alpha=0.5, color=c)
            mean, half = _band(sm)
            ax.plot(x, mean, lw=1.8, color=c, label=f"{r.label} (n={sm.shape[0]})")
            ax.fill_between(x, mean - half, mean + half, color=c, alpha=0.18, lw=0)
        ax.set_title(_setting_title(setting) or data.plan.name, fontsize=10)
        ax.set_xlabel("env steps per seed")
        ax.set_ylabel("training episode return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(groups):]:
        ax.axis("off")
    fig.suptitle(f"{data.plan.name}: learning curves (smoothed mean over seeds, 95% CI band; dotted: raw mean)",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def reward_terms(data: SweepData, path: Path) -> Path | None:
    groups = [(s, [r for r in runs if r.finished]) for s, runs in data.settings()]
    groups = [(s, runs) for s, runs in groups if runs][:6]
    if not groups:
        return None
    plt = _plt()
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 3.4 * len(groups)), dpi=110, squeeze=False)
    colors = _colors([r.label for r in data.runs])
    x = np.arange(len(TERM_NAMES))
    for ax, (setting, runs) in zip(axes[:, 0], groups):
        width = 0.8 / len(runs)
        for i, r in enumerate(runs):
            cis = [mean_ci(r.eval_values(t)) for t in TERM_NAMES]
            means = [c["mean"] for c in cis]
            halves = [0.0 if math.isnan(c["half"]) else c["half"] for c in cis]
            ax.bar(x + (i - (len(runs) - 1) / 2) * width, means, width, yerr=halves, capsize=2,
                   color=colors[r.label], label=r.label)
        ax.set_xticks(x, TERM_NAMES)
        ax.axhline(0, color="black", lw=0.6)
        ax.set_ylabel("per-step mean (unweighted)")
        ax.set_title(_setting_title(setting) or data.plan.name, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{data.plan.name}: reward terms of the final policies (mean over seeds, 95% CI)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def eval_generalisation(data: SweepData, key: str, path: Path) -> Path | None:
    """Return of the trained policies evaluated at each value of `key` ([evaluate.at])."""
    runs = [r for r in data.runs if r.finished]
    if not runs:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.4), dpi=110)
    colors = _colors([r.label for r in data.runs])
    for r in runs:
        xs, ms, hs = _eval_curve(r, key)
        if not xs:
            continue
        c = colors[r.label]
        label = r.label + (f" [{_setting_title(tuple(r.plan.setting.items()))}]" if r.plan.setting else "")
        ax.plot(xs, ms, marker="o", ms=3, color=c, label=label)
        ax.fill_between(xs, np.array(ms) - hs, np.array(ms) + hs, color=c, alpha=0.18, lw=0)
        onset = decay_onset(xs, ms)
        if onset is not None:
            ax.axvline(onset, color=c, ls="--", lw=0.9)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(f"{key} at evaluation (trained at {format_value(runs[0].plan.env.get(key))})")
    ax.set_ylabel("evaluated episode return")
    ax.set_title(f"{data.plan.name}: generalisation over {key} (mean over seeds, 95% CI; dashed: decay onset)",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def _eval_curve(run, key: str):
    curve = run.eval_curve(key)
    hs = [0.0 if math.isnan(c["half"]) else c["half"] for _, c in curve]
    return [x for x, _ in curve], [c["mean"] for _, c in curve], np.array(hs)


def trained_over(data: SweepData, key: str, path: Path) -> Path | None:
    """Runs trained at each value of the env field `key`: evaluated return and best training
    return against it, one line per method (Figs. 5 and 6)."""
    by_method: dict[str, list] = {}
    for r in data.runs:
        if key in r.plan.setting and r.finished and isinstance(r.plan.setting[key], (int, float)):
            by_method.setdefault(r.label, []).append(r)
    if not by_method:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), dpi=110)
    colors = _colors(list(by_method))
    for label, runs in by_method.items():
        runs = sorted(runs, key=lambda r: r.plan.setting[key])
        xs = [r.plan.setting[key] for r in runs]
        for ax, values in ((axes[0], [r.eval_values() for r in runs]), (axes[1], [r.best_values() for r in runs])):
            cis = [mean_ci(v) for v in values]
            ms = [c["mean"] for c in cis]
            hs = [0.0 if math.isnan(c["half"]) else c["half"] for c in cis]
            ax.errorbar(xs, ms, yerr=hs, marker="o", ms=4, capsize=3, color=colors[label], label=label)
    axes[0].set_ylabel("evaluated return of the final policy")
    axes[1].set_ylabel("best smoothed training return")
    from matplotlib.ticker import MaxNLocator

    for ax in axes:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel(f"{key} (trained and evaluated at)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{data.plan.name}: reward against {key} (mean over seeds, 95% CI)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def setting_outcomes(data: SweepData, path: Path) -> Path | None:
    """Bars per setting of each learner (95% CI over seeds) and each built-in policy evaluated on
    the same worlds: return, coverage, relay connectivity, chosen altitude. Drawn when the sweep
    evaluates built-in policies ([evaluate] builtin)."""
    groups = [(s, [r for r in runs if r.finished]) for s, runs in data.settings()]
    groups = [(s, runs) for s, runs in groups if runs]
    if not groups or not any(runs[0].builtin() for _, runs in groups):
        return None
    methods = list(dict.fromkeys([r.label for _, runs in groups for r in runs]
                                 + [f"{n} (built-in)" for _, runs in groups for n in runs[0].builtin()]))
    metrics = (("return", "evaluated return"), ("coverage", "coverage"), ("connectivity", "relay connectivity"),
               ("altitude_m", "mean altitude of live UAVs (m)"))
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(max(9.0, 1.3 * len(groups) * len(methods) / 2 + 3), 7.5), dpi=110)
    colors = _colors(methods)
    width = 0.8 / len(methods)
    for ax, (metric, title) in zip(axes.flat, metrics):
        for k, method in enumerate(methods):
            xs, ms, hs = [], [], []
            for g, (_, runs) in enumerate(groups):
                run = next((r for r in runs if r.label == method), None)
                builtin = runs[0].builtin().get(method.removesuffix(" (built-in)"))
                if run is not None and run.eval_values(metric):
                    c = mean_ci(run.eval_values(metric))
                    m, h = c["mean"], 0.0 if math.isnan(c["half"]) else c["half"]
                elif builtin is not None and metric in builtin:
                    m, h = builtin[metric]["mean"], 0.0
                else:
                    continue
                xs.append(g - 0.4 + (k + 0.5) * width)
                ms.append(m)
                hs.append(h)
            ax.bar(xs, ms, width, yerr=hs, capsize=2, color=colors[method], label=method,
                   hatch="//" if method.endswith("(built-in)") else None, edgecolor="white")
        ax.set_xticks(range(len(groups)), [_setting_title(s) or "base" for s, _ in groups], rotation=20,
                      fontsize=7, ha="right")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{data.plan.name}: outcomes by setting (learners: mean over seeds, 95% CI; built-in policies "
                 "hatched, same worlds)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def epsilon_schedules(data: SweepData, path: Path) -> Path | None:
    """ε over training per run, and the evaluated return against each swept ε field."""
    keys = data.swept_eps_keys()
    runs = [r for r in data.runs if r.eps is not None]
    if not keys or not runs:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 1 + len(keys), figsize=(5.6 * (1 + len(keys)), 4.0), dpi=110, squeeze=False)
    colors = _colors([r.label for r in data.runs])
    ax = axes[0, 0]
    seen = set()
    for r in runs:
        if r.label not in seen:  # one schedule per method: the settings of a sweep share it
            seen.add(r.label)
            ax.step(r.eps[0], r.eps[1], where="post", color=colors[r.label], label=r.label)
    ax.set_xlabel("env steps per seed")
    ax.set_ylabel("ε (share of replaced actions)")
    ax.set_title("ε schedule", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    for ax, key in zip(axes[0, 1:], keys):
        for setting, group in data.settings():  # one line per env setting
            pts = sorted(((r.plan.train[key], mean_ci(r.eval_values())) for r in group
                          if key in r.plan.method and r.finished), key=lambda p: p[0])
            if pts:
                ax.errorbar([p[0] for p in pts], [p[1]["mean"] for p in pts],
                            yerr=[0.0 if math.isnan(p[1]["half"]) else p[1]["half"] for p in pts], marker="o",
                            capsize=3, label=_setting_title(setting) or None)
        if any(s for s, _ in data.settings()):
            ax.legend(fontsize=7)
        ax.set_xlabel(key)
        ax.set_ylabel("evaluated return (mean over seeds, 95% CI)")
        ax.set_title(f"final reward against {key}", fontsize=10)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
