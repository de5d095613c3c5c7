"""The statistics of the report: seeds are the unit (independent replicas), 95% everywhere.

- `mean_ci`: mean and Student-t confidence interval of a few per-seed values.
- `compare`: a against b (e.g. Mix-Greedy against MAPPO): difference of means, two-tailed
  t-tests with equal variances (Student, pooled; the paper's test) and without (Welch,
  Welch-Satterthwaite df), each with its p-value and the CI of the difference.
- `decay_onset`: where a reward-vs-NFZ-count curve starts to fall for good.
- `smooth`: the exponential smoothing of learning curves (TensorBoard's, debiased).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats as sps

CONFIDENCE = 0.95
# decay onset: a count is "decayed" when the mean return is more than ONSET_DROP x |baseline|
# below the baseline, the mean over the ONSET_BASE smallest counts evaluated
ONSET_DROP = 0.10
ONSET_BASE = 3


def t_quantile(df: float, confidence: float = CONFIDENCE) -> float:
    return float(sps.t.ppf(0.5 + confidence / 2, df))


def mean_ci(values: Sequence[float], confidence: float = CONFIDENCE) -> dict[str, float]:
    """{'mean', 'std' (ddof 1), 'n', 'half' (t half-width), 'lo', 'hi'}; NaN half-width for n < 2."""
    x = np.asarray([v for v in values if not math.isnan(v)], dtype=float)
    n = len(x)
    mean = float(x.mean()) if n else math.nan
    std = float(x.std(ddof=1)) if n > 1 else math.nan
    half = t_quantile(n - 1, confidence) * std / math.sqrt(n) if n > 1 else math.nan
    return {"mean": mean, "std": std, "n": n, "half": half, "lo": mean - half, "hi": mean + half}


def compare(a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE) -> dict[str, float]:
    """a vs b: diff = mean(a) - mean(b), lead_pct = 100 diff / |mean(b)|, and per test
    (student, welch): t, df, p (two-tailed), lo/hi of the CI of the difference."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    na, nb = len(a), len(b)
    ma, mb = float(a.mean()), float(b.mean())
    va = float(a.var(ddof=1)) if na > 1 else math.nan
    vb = float(b.var(ddof=1)) if nb > 1 else math.nan
    diff = ma - mb
    out: dict[str, float] = {"mean_a": ma, "mean_b": mb, "n_a": na, "n_b": nb, "diff": diff,
                             "lead_pct": 100.0 * diff / abs(mb) if mb != 0 else math.nan}
    # Student: pooled variance, df = na + nb - 2
    df_s = na + nb - 2
    sp2 = ((na - 1) * va + (nb - 1) * vb) / df_s if df_s > 0 else math.nan
    se_s = math.sqrt(sp2 * (1 / na + 1 / nb)) if df_s > 0 else math.nan
    # Welch: separate variances, Welch-Satterthwaite df
    wa, wb = va / na, vb / nb
    se_w = math.sqrt(wa + wb)
    den = (wa ** 2 / (na - 1) if na > 1 else math.nan) + (wb ** 2 / (nb - 1) if nb > 1 else math.nan)
    df_w = (wa + wb) ** 2 / den if den > 0 else math.nan
    for name, se, df in (("student", se_s, df_s), ("welch", se_w, df_w)):
        ok = se > 0 and df > 0 and not math.isnan(se) and not math.isnan(df)
        t = diff / se if ok else math.nan
        p = float(2 * sps.t.sf(abs(t), df)) if ok else math.nan
        half = t_quantile(df, confidence) * se if ok else math.nan
        out.update({f"{name}_t": t, f"{name}_df": float(df), f"{name}_p": p, f"{name}_se": se,
                    f"{name}_lo": diff - half, f"{name}_hi": diff + half})
    return out


def decay_onset(xs: Sequence[float], ys: Sequence[float], drop: float = ONSET_DROP,
                base: int = ONSET_BASE) -> float | None:
    """The smallest x from which y stays more than drop x |baseline| below the baseline (the
    mean y of the `base` smallest x) at every larger x; None if the curve never falls so."""
    order = np.argsort(np.asarray(xs, dtype=float))
    x = np.asarray(xs, dtype=float)[order]
    y = np.asarray(ys, dtype=float)[order]
    if len(x) <= base:
        return None
    baseline = float(y[:base].mean())
    below = y < baseline - drop * abs(baseline)
    onset = None
    for i in range(len(x) - 1, base - 1, -1):  # walk back from the largest count while it stays below
        if not below[i]:
            break
        onset = float(x[i])
    return onset


def smooth(values: Sequence[float], weight: float = 0.8) -> np.ndarray:
    """Debiased exponential moving average (TensorBoard's smoothing slider)."""
    out = np.empty(len(values))
    acc, norm = 0.0, 0.0
    for i, v in enumerate(values):
        acc = weight * acc + (1 - weight) * v
        norm = weight * norm + (1 - weight)
        out[i] = acc / norm
    return out


def fmt_p(p: float) -> str:
    if math.isnan(p):
        return "n/a"
    return f"{p:.4f}" if p >= 1e-4 else f"{p:.1e}"
