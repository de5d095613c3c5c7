"""The report's statistics against a worked example computed by hand, and the report of a
hand-made sweep folder showing exactly those numbers.

Worked example: a = [2, 6] (Mix-Greedy, 2 seeds), b = [1, 1, 1] (MAPPO, 3 seeds).
    mean a = 4, s_a^2 = 8; mean b = 1, s_b^2 = 0; diff = 3; lead = 100 * 3 / 1 = +300 %.
  Student (equal variances): s_p^2 = (1*8 + 2*0) / 3 = 8/3, SE = sqrt(8/3 * (1/2 + 1/3)) = sqrt(20/9)
    = 1.490712, t = 3 / SE = 2.012461, df = 3. For df = 3 the t CDF is closed-form: with
    x = t / sqrt(3), p = 1 - (2/pi) (x / (1 + x^2) + atan x); x^2 = 1.35, so
    p = 1 - (2/pi) (0.494423 + 0.860144) = 0.137655.
    CI: 3 ± t(0.975, 3) SE = 3 ± 3.182446 * 1.490712 = 3 ± 4.744111 -> [-1.744111, 7.744111].
  Welch: SE = sqrt(8/2 + 0/3) = 2, t = 1.5, df = (4 + 0)^2 / (4^2 / 1 + 0) = 1 (Cauchy):
    p = 1 - (2/pi) atan 1.5 = 0.374334; CI: 3 ± tan(0.475 pi) * 2 = 3 ± 25.412409.
  Mean CI of [2, 4, 6]: mean 4, s = 2, t(0.975, 2) = 0.95 / sqrt(2 * 0.975 * 0.025) = 4.302653,
    half-width = 4.302653 * 2 / sqrt(3) = 4.968275.
"""

from __future__ import annotations

import json
import math

import pytest

from tirelay.train.experiments.report import AVERAGE_COLUMNS, TEST_COLUMNS, write_report
from tirelay.train.experiments.stats import compare, decay_onset, mean_ci, smooth
from tirelay.train.experiments.sweep import RunPlan, SweepPlan
from tirelay.train.experiments.sweep_exec import PLAN_NAME, RESULT_FORMAT, RESULT_NAME
from tirelay.rollout import EPISODE_METRICS

A, B = [2.0, 6.0], [1.0, 1.0, 1.0]


def test_mean_ci_is_the_student_t_interval_over_seeds():
    c = mean_ci([2.0, 4.0, 6.0])
    assert (c["mean"], c["std"], c["n"]) == (4.0, 2.0, 3)
    assert c["half"] == pytest.approx(4.968275, abs=1e-6)
    assert (c["lo"], c["hi"]) == pytest.approx((4 - 4.968275, 4 + 4.968275), abs=1e-6)
    assert math.isnan(mean_ci([5.0])["half"])


def test_student_t_test_with_equal_variances_matches_the_hand_computation():
    c = compare(A, B)
    assert c["diff"] == 3.0 and c["lead_pct"] == pytest.approx(300.0)
    assert c["student_df"] == 3
    assert c["student_se"] == pytest.approx(math.sqrt(20 / 9))
    assert c["student_t"] == pytest.approx(2.012461, abs=1e-6)
    assert c["student_p"] == pytest.approx(0.137655, abs=1e-6)
    assert (c["student_lo"], c["student_hi"]) == pytest.approx((-1.744111, 7.744111), abs=1e-5)


def test_welch_t_test_matches_the_hand_computation():
    c = compare(A, B)
    assert c["welch_se"] == pytest.approx(2.0)
    assert c["welch_t"] == pytest.approx(1.5)
    assert c["welch_df"] == pytest.approx(1.0)
    assert c["welch_p"] == pytest.approx(1 - 2 / math.pi * math.atan(1.5), abs=1e-9)
    assert (c["welch_lo"], c["welch_hi"]) == pytest.approx((3 - 25.412409, 3 + 25.412409), abs=1e-5)


def test_the_tests_agree_with_scipy_on_other_numbers():
    from scipy import stats

    a, b = [3.1, 4.7, 5.2, 6.0], [2.2, 2.9, 4.4]
    c = compare(a, b)
    for name, equal in (("student", True), ("welch", False)):
        ref = stats.ttest_ind(a, b, equal_var=equal)
        ci = ref.confidence_interval(0.95)
        assert c[f"{name}_t"] == pytest.approx(ref.statistic)
        assert c[f"{name}_p"] == pytest.approx(ref.pvalue)
        assert (c[f"{name}_lo"], c[f"{name}_hi"]) == pytest.approx((ci.low, ci.high))


def test_decay_onset_is_where_the_curve_stays_below_the_baseline():
    xs = [1, 2, 3, 4, 5, 6, 7]
    assert decay_onset(xs, [10, 10, 10, 10, 9.5, 8, 7]) == 6  # 9.5 is within 10% of the baseline 10
    assert decay_onset(xs, [10, 10, 10, 8, 10, 8, 8]) == 6  # the dip at 4 recovers: not an onset
    assert decay_onset(xs, [10, 10, 10, 9.5, 9.2, 9.1, 9.05]) is None
    assert decay_onset(xs, [-10, -10, -10, -12, -12, -12, -12]) == 4  # |baseline| for negative rewards


def test_smoothing_is_a_debiased_ema():
    assert smooth([5.0, 5.0, 5.0]).tolist() == pytest.approx([5.0, 5.0, 5.0])
    assert smooth([0.0, 10.0], weight=0.5)[1] == pytest.approx((0.5 * 0 * 0.5 + 0.5 * 10) / 0.75)


def _fake_run(sweep_dir, name, label, algo, returns):
    per = [{m: {"mean": (r if m == "return" else 0.0), "std": 0.0, "ci95": 0.0, "n": 10} for m in EPISODE_METRICS}
           for r in returns]
    d = sweep_dir / name
    d.mkdir()
    result = {"format": RESULT_FORMAT, "version": 1, "run": name, "evaluation": {
        "episodes": 10, "settings": [{"overrides": {}, "per_replica": per, "across": {}}]}}
    (d / RESULT_NAME).write_text(json.dumps(result))
    return RunPlan(name, label, {"algo": algo}, {}, {"algo": algo, "seeds": len(returns), "steps": 100})


def test_the_report_shows_the_worked_example(tmp_path):
    runs = [_fake_run(tmp_path, "algo=mixgreedy", "MG", "mixgreedy", A),
            _fake_run(tmp_path, "algo=mappo", "MAPPO", "mappo", B),
            RunPlan("algo=masac", "MASAC", {"algo": "masac"}, {}, {"algo": "masac"})]  # no result.json yet
    plan = SweepPlan("worked", "quick", "by hand", runs, evaluate={"episodes": 10, "deterministic": True,
                                                                  "seed": 1_000_003, "at": {}},
                     paper={"average_reward": {"MG": 43.42, "MAPPO": 29.76}, "lead_over_mappo_pct": 45.9})
    (tmp_path / PLAN_NAME).write_text(json.dumps(plan.to_dict()))
    text = write_report([tmp_path], tmp_path / "report").read_text()
    for col in AVERAGE_COLUMNS + TEST_COLUMNS:
        assert col in text, col
    row = "| — | MG | MAPPO | +3.00 | 2.012 (3) | 0.1377 | [-1.74, 7.74] | 1.500 (1.00) | 0.3743 | [-22.41, 28.41] |"
    assert row in text
    assert "4.00 ± 25.41" in text and "+300.0%" in text  # mean ± t(0.975, 1) s / sqrt(2)
    assert "Lead of MG over MAPPO: paper +45.9%, ours +300.0%." in text
    assert "the same as the paper" in text
    assert "| — | MASAC | `algo=masac` | 0 | not finished |" in text


def _fake_curve_run(sweep_dir, name, label, params, n_uavs, level):
    """A finished run with a metrics.csv (2 seeds, 10 iterations) and one evaluation setting."""
    from tirelay.train.logger import COLUMNS

    d = sweep_dir / name
    d.mkdir()
    lines = [",".join(COLUMNS)]
    for it in range(1, 11):
        for seed in (0, 1):
            row = {c: "" for c in COLUMNS}
            row.update(iteration=it, seed=seed, env_steps=100 * it, return_mean=level + it + seed,
                       eps=max(0.05, params.get("eps", 0.0) * 0.5 ** (it // 3)))
            lines.append(",".join(str(row[c]) for c in COLUMNS))
    (d / "metrics.csv").write_text("\n".join(lines) + "\n")
    per = [{m: {"mean": (level + s if m == "return" else 0.1), "std": 0.0, "ci95": 0.0, "n": 4}
            for m in EPISODE_METRICS} for s in (0, 1)]
    result = {"format": RESULT_FORMAT, "version": 1, "run": name,
              "evaluation": {"settings": [{"overrides": {}, "per_replica": per, "across": {}}]}}
    (d / RESULT_NAME).write_text(json.dumps(result))
    train = {"seeds": 2, "steps": 1000, **params}
    return RunPlan(name, label, {**params, "n_uavs": n_uavs}, {"n_uavs": n_uavs}, train)


def test_the_report_draws_the_figures_a_grid_over_uavs_and_eps_supports(tmp_path):
    runs = [_fake_curve_run(tmp_path, f"algo={a},eps={e},n_uavs={n}", f"{a} {e}",
                            {"algo": a, "eps": e}, n, 10 * n + (5 if a == "mixgreedy" else 0))
            for n in (1, 2, 3) for a, e in (("mixgreedy", 0.5), ("mixgreedy", 0.97), ("mappo", 0.0))]
    plan = SweepPlan("grid", "quick", "by hand", runs, evaluate={"episodes": 4, "deterministic": True,
                                                                "seed": 1_000_003, "at": {}})
    (tmp_path / PLAN_NAME).write_text(json.dumps(plan.to_dict()))
    out = tmp_path / "report"
    text = write_report([tmp_path], out).read_text()
    for fig in ("learning_curves", "reward_terms", "reward_against_n_uavs", "epsilon_schedules"):
        assert (out / f"{tmp_path.name}_{fig}.png").exists(), fig
    assert "### Trained at each n_uavs" in text
    assert text.count("| UAVs=2 | mixgreedy 0.5 | mappo 0.0 |") == 1  # tests within each setting
