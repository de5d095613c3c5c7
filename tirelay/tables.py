"""Plain-text tables of the commands' results."""

from __future__ import annotations


def format_table(header: list[str], rows: list[list[str]]) -> str:
    """Right-aligned columns under a header and a rule."""
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = lambda r: "  ".join(str(x).rjust(w) for x, w in zip(r, widths))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)])


def metrics_table(summaries: dict[str, dict]) -> str:
    """Episode metrics (mean ± 95% CI half-width), one column per policy or replica."""
    from tirelay.rollout import EPISODE_METRICS

    names = list(summaries)
    rows = [[m] + [f"{summaries[n][m]['mean']:.3f} ± {summaries[n][m]['ci95']:.3f}" for n in names]
            for m in EPISODE_METRICS]
    return format_table(["metric (per episode; terms per step)"] + names, rows)
