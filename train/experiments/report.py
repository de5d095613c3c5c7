"""`tirelay report`: report.md and its figures for one or more sweep folders.

Every number in report.md comes from report_data (what a run left) and stats (how it is
tested); the paper's values come from the sweep file's [paper] table.
"""

from __future__ import annotations

import math
from pathlib import Path

from scipy import stats as sps

from tirelay.io import atomic_write_text
from tirelay.train.experiments import report_plots as plots
from tirelay.train.experiments.report_data import LAST_FRACTION, SweepData, baseline_of, load_sweep, term_values
from tirelay.train.experiments.stats import ONSET_BASE, ONSET_DROP, compare, decay_onset, fmt_p, mean_ci
from tirelay.train.experiments.naming import pretty
from tirelay.types import TERM_NAMES

AVERAGE_COLUMNS = ("setting", "method", "run", "seeds", "average reward (eval) ± 95% CI", "95% CI",
                   f"training return (last {LAST_FRACTION:.0%}) ± 95% CI", "best training return",
                   "lead over MAPPO")
TEST_COLUMNS = ("setting", "method", "vs", "difference", "Student t (df)", "Student p (two-tailed)",
                "Student 95% CI of difference", "Welch t (df)", "Welch p (two-tailed)",
                "Welch 95% CI of difference")
PAPER_COLUMNS = ("method", "paper average reward", "paper ratio to MAPPO", "paper rank", "our average reward",
                 "our ratio to MAPPO", "our rank", "paper min-max normalised", "our min-max normalised")
ONSET_COLUMNS = ("method", "decay onset (ours)", "decay onset (paper)")
OUTCOME_METRICS = ("return", "coverage", "connectivity", "energy_mah", "altitude_m", "p_los")

DEFINITIONS = f"""\
## Definitions

- **Average reward** (the headline number, "eval"): for each seed, the mean return of its
  final policy (deterministic: the Gaussian means) over the first episode of each of E fresh
  evaluation worlds (seeds unused in training; the same worlds for every seed and run); the
  table gives the mean over seeds with a Student-t 95% CI over seeds.
- **Training return**: for each seed, the mean of the last {LAST_FRACTION:.0%} (at least one)
  of its training-curve points, a point being an iteration's `return_mean` in metrics.csv
  (the mean return of the episodes that finished in that iteration; iterations where none
  finished have no point); then the mean over seeds. **Best training return** (Fig. 6's "highest reward"): per seed
  the maximum of the smoothed training curve (debiased EMA, weight 0.8), mean over seeds.
- **Statistics unit = seeds** (independent replicas trained as one population). The
  tests compare per-seed average rewards: two-tailed t-tests with equal variances (Student,
  pooled variance, df = n1 + n2 - 2; the paper's test) and without (Welch, Welch-Satterthwaite
  df). The CI of a difference is diff ± t(0.975, df) · SE with each test's SE and df.
- **Lead over MAPPO** = 100 · (mean - mean_MAPPO) / |mean_MAPPO|, within the same setting.
- **Decay onset** (Fig. 5): with R(k) the average reward at NFZ count k and the baseline
  the mean of R over the {ONSET_BASE} smallest counts, the onset is the smallest k from which R
  stays more than {ONSET_DROP:.0%} of |baseline| below the baseline at every larger count
  evaluated ("none" if it never does).
- **Comparing with the paper**: absolute rewards are not comparable (our reward and
  episode differ in scale), so the report compares the ordering (rank, Kendall's τ), the
  ratio to MAPPO and min-max normalised scores ((x - min) / (max - min) over the methods
  present in both), which do not depend on the reward's scale or offset.
"""


def md_table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _pm(c: dict) -> str:
    if c["n"] == 0 or math.isnan(c["mean"]):
        return "n/a"
    return f"{c['mean']:.2f} ± {c['half']:.2f}" if not math.isnan(c["half"]) else f"{c['mean']:.2f}"


def _interval(lo: float, hi: float) -> str:
    return "n/a" if math.isnan(lo) else f"[{lo:.2f}, {hi:.2f}]"


def _setting_name(setting: tuple) -> str:
    return pretty(dict(setting)) if setting else "—"


# ------------------------------------------------------------------ sections
def average_table(data: SweepData) -> tuple[str, str]:
    rows, tests = [], []
    for setting, runs in data.settings():
        base = baseline_of(runs)
        for r in runs:
            if not r.finished:
                rows.append([_setting_name(setting), r.label, f"`{r.name}`", 0, "not finished", "", "", "", ""])
                continue
            ev = mean_ci(r.eval_values())
            lead = "—"
            if base is not None and r is not base:
                cmp = compare(r.eval_values(), base.eval_values())
                lead = f"{cmp['lead_pct']:+.1f}%"
                tests.append([_setting_name(setting), r.label, base.label, f"{cmp['diff']:+.2f}",
                              f"{cmp['student_t']:.3f} ({cmp['student_df']:.0f})", fmt_p(cmp["student_p"]),
                              _interval(cmp["student_lo"], cmp["student_hi"]),
                              f"{cmp['welch_t']:.3f} ({cmp['welch_df']:.2f})", fmt_p(cmp["welch_p"]),
                              _interval(cmp["welch_lo"], cmp["welch_hi"])])
            rows.append([_setting_name(setting), r.label, f"`{r.name}`", ev["n"], _pm(ev),
                         _interval(ev["lo"], ev["hi"]),
                         _pm(mean_ci(r.train_values())), _pm(mean_ci(r.best_values())), lead])
    avg = md_table(AVERAGE_COLUMNS, rows)
    test = md_table(TEST_COLUMNS, tests) if tests else "(no finished MAPPO baseline in this sweep: no tests)"
    return avg, test


def paper_table(data: SweepData) -> str | None:
    paper = data.plan.paper.get("average_reward")
    if not paper:
        return None
    runs = [r for r in data.settings()[0][1] if r.finished] if data.settings() else []
    ours = {r.label: mean_ci(r.eval_values())["mean"] for r in runs}
    mappo_label = next((r.label for r in runs if r.algo == "mappo"), None)
    p_mappo = paper.get(mappo_label) if mappo_label else None
    o_mappo = ours.get(mappo_label) if mappo_label else None
    common = [k for k in paper if k in ours]

    def ranks(d: dict) -> dict:
        return {k: i + 1 for i, k in enumerate(sorted(d, key=lambda k: -d[k]))}

    def norm(d: dict) -> dict:
        lo, hi = min(d.values()), max(d.values())
        return {k: (v - lo) / (hi - lo) if hi > lo else math.nan for k, v in d.items()}

    pc = {k: paper[k] for k in common}
    oc = {k: ours[k] for k in common}
    pr, orank = ranks(pc), ranks(oc)
    pn, on = (norm(pc), norm(oc)) if len(common) > 1 else ({}, {})
    rows = []
    for k in paper:
        has = k in ours
        rows.append([k, f"{paper[k]:.2f}", f"{paper[k] / p_mappo:.3f}" if p_mappo else "—", pr.get(k, "—"),
                     f"{ours[k]:.2f}" if has else "not run / not finished",
                     f"{ours[k] / o_mappo:.3f}" if has and o_mappo and o_mappo > 0 else "—",
                     orank.get(k, "—"), f"{pn[k]:.3f}" if k in pn else "—", f"{on[k]:.3f}" if k in on else "—"])
    text = [md_table(PAPER_COLUMNS, rows), ""]
    if len(common) > 1:
        tau = sps.kendalltau([pc[k] for k in common], [oc[k] for k in common]).statistic
        same = [pr[k] for k in common] == [orank[k] for k in common]
        text.append(f"Ordering over the {len(common)} methods present in both: "
                    f"{'the same as the paper' if same else 'differs from the paper'} (Kendall's τ = {tau:.2f}).")
    lead = data.plan.paper.get("lead_over_mappo_pct")
    if lead is not None and common:
        top = max(pc, key=pc.get)
        ours_lead = 100 * (oc[top] - o_mappo) / abs(o_mappo) if o_mappo else math.nan
        text.append(f"Lead of {top} over MAPPO: paper {lead:+.1f}%, ours {ours_lead:+.1f}%.")
    note = data.plan.paper.get("note")
    if note:
        text.append(f"\nPaper: {note}")
    return "\n".join(text)


def generalisation_section(data: SweepData, key: str) -> str:
    runs = [r for r in data.runs if r.finished]
    values = list(data.plan.evaluate["at"][key])

    def title(r) -> str:
        return r.label + (f" [{_setting_name(tuple(r.plan.setting.items()))}]" if r.plan.setting else "")

    curves = {r.name: r.eval_curve(key) for r in runs}
    rows = [[v] + [_pm(curves[r.name][j][1]) for r in runs] for j, v in enumerate(values)]
    out = [f"Final policies (trained at {key} = {runs[0].plan.env.get(key) if runs else '?'}) evaluated at each "
           f"{key}: average reward ± 95% CI over seeds.", "", md_table([key] + [title(r) for r in runs], rows)]
    if key == "n_nfz":
        paper = data.plan.paper.get("decay_onset", {})
        orow = []
        for r in runs:
            onset = decay_onset([x for x, _ in curves[r.name]], [c["mean"] for _, c in curves[r.name]])
            orow.append([title(r), "none" if onset is None else f"{onset:g}", paper.get(r.label, "—")])
        out += ["", "Decay onset over the NFZ count (definition above):", "", md_table(ONSET_COLUMNS, orow)]
    return "\n".join(out)


def trained_over_section(data: SweepData, key: str) -> str:
    by_method: dict[str, dict] = {}
    values = []
    for r in data.runs:
        if key in r.plan.setting and r.finished:
            v = r.plan.setting[key]
            values += [v] if v not in values else []
            by_method.setdefault(r.label, {})[str(v)] = r
    header = [key] + [f"{m} (eval)" for m in by_method] + [f"{m} (best training)" for m in by_method]
    rows = []
    for v in values:
        runs_at = [by_method[m].get(str(v)) for m in by_method]
        rows.append([v] + [_pm(mean_ci(r.eval_values())) if r else "—" for r in runs_at]
                    + [_pm(mean_ci(r.best_values())) if r else "—" for r in runs_at])
    out = [md_table(header, rows)]
    if key == "n_nfz":
        paper = data.plan.paper.get("decay_onset", {})
        orow = []
        for m, runs in by_method.items():
            pts = sorted((rr.plan.setting[key], mean_ci(rr.eval_values())["mean"]) for rr in runs.values())
            onset = decay_onset([p[0] for p in pts], [p[1] for p in pts])
            orow.append([m, "none" if onset is None else f"{onset:g}", paper.get(m, "—")])
        out += ["", "Decay onset over the NFZ count trained at (definition above):", "", md_table(ONSET_COLUMNS, orow)]
    return "\n".join(out)


def outcomes_table(data: SweepData) -> str:
    """Per setting: each learner's outcomes (± 95% CI over seeds), then each built-in policy's
    on the same worlds (one policy: a mean over the episodes)."""
    rows = []
    for setting, runs in data.settings():
        done = [r for r in runs if r.finished]
        for r in done:
            rows.append([_setting_name(setting), r.label] + [_pm(mean_ci(r.eval_values(m))) for m in OUTCOME_METRICS])
        builtin = done[0].builtin() if done else {}
        for name, summary in builtin.items():
            rows.append([_setting_name(setting), f"{name} (built-in)"]
                        + [f"{summary[m]['mean']:.2f}" if m in summary else "n/a" for m in OUTCOME_METRICS])
    return md_table(["setting", "method", *OUTCOME_METRICS], rows)


def terms_table(data: SweepData) -> str:
    rows = []
    for setting, runs in data.settings():
        for r in runs:
            if r.finished:
                tv = term_values(r)
                rows.append([_setting_name(setting), r.label] + [_pm(mean_ci(tv[t])) for t in TERM_NAMES])
    return md_table(["setting", "method", *TERM_NAMES], rows)


# ------------------------------------------------------------------ the report
def sweep_section(data: SweepData, out: Path) -> str:
    plan = data.plan
    prefix = data.path.name
    n_done = sum(r.finished for r in data.runs)
    eval_ = plan.evaluate
    seeds = sorted({r.plan.train.get("seeds") for r in data.runs} - {None})
    parts = [f"## Sweep `{plan.name}` ({plan.budget} budget) — {data.path}", ""]
    if plan.description:
        parts += [plan.description, ""]
    parts += [f"- figures of the paper: {', '.join(plan.figures) or '—'}",
              f"- runs finished: {n_done} of {len(data.runs)}; seeds per run: {', '.join(map(str, seeds)) or '—'}",
              f"- budget: {plan.budget}" + (f" ({plan.budget_description})" if plan.budget_description else ""),
              f"- evaluation: {eval_['episodes']} fresh worlds per seed (seed {eval_['seed']}), "
              f"{'deterministic' if eval_['deterministic'] else 'sampled'} actions"
              + (f"; also at {', '.join(f'{k} = {v}' for k, v in eval_['at'].items())}" if eval_["at"] else "")
              + (f"; built-in policies on the same worlds: {', '.join(eval_['builtin'])}" if eval_.get("builtin") else ""),
              ""]
    figs = []
    for what, fn, args in (("learning curves", plots.learning_curves, ()),
                           ("reward terms", plots.reward_terms, ()),
                           *[(f"generalisation over {k}", plots.eval_generalisation, (k,)) for k in data.at_keys()],
                           *[(f"reward against {k}", plots.trained_over, (k,)) for k in data.swept_env_keys()],
                           ("outcomes by setting", plots.setting_outcomes, ()),
                           ("ε schedules", plots.epsilon_schedules, ())):
        slug = what.replace(" ", "_").replace("ε", "epsilon")
        p = fn(data, *args, out / f"{prefix}_{slug}.png")
        if p is not None:
            figs.append((what, p.name))
    avg, tests = average_table(data)
    parts += ["", "### Average reward", "", avg, "", "### Tests against MAPPO (per-seed average rewards)", "", tests]
    paper = paper_table(data)
    if paper:
        parts += ["", "### Against the paper", "", paper]
    for k in data.at_keys():
        parts += ["", f"### Generalisation over {k} (evaluation)", "", generalisation_section(data, k)]
    for k in data.swept_env_keys():
        parts += ["", f"### Trained at each {k}", "", trained_over_section(data, k)]
    if any(r.finished for r in data.runs):
        parts += ["", "### Outcomes in evaluation (altitude_m: mean altitude of the live UAVs; p_los: mean "
                  "air-ground LoS probability)", "", outcomes_table(data)]
        parts += ["", "### Reward terms (per-step means in evaluation, unweighted, ± 95% CI over seeds)", "",
                  terms_table(data)]
    if figs:
        parts += ["", "### Figures", ""] + [f"![{what}]({name})" for what, name in figs]
    return "\n".join(parts)


def write_report(sweep_dirs: list[Path], out: Path) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections = [sweep_section(load_sweep(d), out) for d in sweep_dirs]
    names = ", ".join(f"`{Path(d).name}`" for d in sweep_dirs)
    text = "\n\n".join([f"# tirelay sweep report: {names}", DEFINITIONS.rstrip(), *sections]) + "\n"
    path = out / "report.md"
    atomic_write_text(path, text)
    return path
