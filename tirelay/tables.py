"""Plain-text tables of the commands' results."""

from __future__ import annotations


def format_table(header: list[str], rows: list[list[str]]) -> str:
    """Right-aligned columns under a header and a rule."""
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = lambda r: "  ".join(str(x).rjust(w) for x, w in zip(r, widths))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)])


def shown_metrics(config=None) -> list[str]:
    """The episode metrics worth a row under `config`: p_los only with channel='a2g', altitude_m only
    with altitude_mode='action' (docs/model.md §13); otherwise they are constants (1 and the fixed
    altitude). All of them with no config."""
    from tirelay.rollout import EPISODE_METRICS

    off = set()
    if config is not None:
        if config.channel != "a2g":
            off.add("p_los")
        if config.altitude_mode != "action":
            off.add("altitude_m")
    return [m for m in EPISODE_METRICS if m not in off]


def metrics_table(summaries: dict[str, dict], config=None) -> str:
    """Episode metrics (mean ± 95% CI half-width), one column per policy or replica; the §13
    metrics only where `config` turns §13 on (shown_metrics)."""
    names = list(summaries)
    rows = [[m] + [f"{summaries[n][m]['mean']:.3f} ± {summaries[n][m]['ci95']:.3f}" for n in names]
            for m in shown_metrics(config)]
    return format_table(["metric (per episode; terms per step)"] + names, rows)
