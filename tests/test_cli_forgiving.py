"""A newcomer's mistakes cost one line, found before torch and Taichi load: misspelt and missing flags, bad
configs, run folders and checkpoint paths, budgets below one iteration; eval acts
deterministically unless told otherwise and shows only the metrics its model has."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tirelay.cli import main

SMALL = ["--set", "n_uavs=2", "--set", "n_ground=3", "--set", "max_steps=10"]
TINY = ["--worlds", "8", "--rollout-steps", "5", "--epochs", "1", "--hidden", "8", "--no-progress"]


def run_cli(*argv: str) -> subprocess.CompletedProcess:
    """`tirelay ARGV` in a fresh interpreter where importing torch or Taichi fails loudly: an error
    that comes out as its one line was found before either loaded (so in well under a second, with
    no timing in the test)."""
    blocker = Path(tempfile.mkdtemp(prefix="no-heavy-imports-"))
    for module in ("torch", "taichi"):
        (blocker / module).mkdir()
        (blocker / module / "__init__.py").write_text(f"raise ImportError('{module} was imported')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(blocker), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "tirelay.cli", *argv], capture_output=True, text=True, timeout=120,
                          env=env)


def assert_one_line_fast(argv: list[str], *needles: str) -> str:
    res = run_cli(*argv)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1, res.stderr
    assert "was imported" not in res.stderr and "Traceback" not in res.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ flags
def test_a_misspelt_flag_names_the_closest_one_on_one_line():
    assert_one_line_fast(["train", "--stpes", "1e5"], "unknown flag --stpes", "did you mean --steps")


def test_a_misspelt_flag_is_reported_before_a_missing_one():
    line = assert_one_line_fast(["train", "--stpes", "1e5", "--out", "runs/x"], "did you mean --steps")
    assert "--out" not in line


def test_a_misspelt_flag_written_with_equals_is_named_too():
    assert_one_line_fast(["eval", "--episdoes=5", "--policy", "hover"], "unknown flag --episdoes",
                         "did you mean --episodes")


def test_a_missing_required_flag_is_one_line_not_the_usage():
    assert_one_line_fast(["train", "--steps", "1e5"], "missing required flag(s): --out", "tirelay train --help")


def test_abbreviations_and_negative_values_are_not_unknown_flags():
    from tirelay.cli import build_parser

    args = build_parser().parse_args(["train", "--out", "x", "--ste", "3e4", "--threads", "-1", "--seed", "-2"])
    assert (args.steps, args.threads, args.seed) == (30_000, -1, -2)


# ------------------------------------------------------------------ refused before torch and Taichi load
def test_a_bad_set_value_is_refused_before_torch_loads(tmp_path):
    assert_one_line_fast(["train", "--out", str(tmp_path / "r"), "--set", "n_uavs=0"], "n_uavs must be >= 1, got 0")


def test_a_misspelt_train_field_is_refused_before_torch_loads(tmp_path):
    assert_one_line_fast(["train", "--out", str(tmp_path / "r"), "--set", "n_grond=3"], "did you mean n_ground")


def test_a_non_empty_run_folder_is_refused_before_torch_loads(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    assert_one_line_fast(["train", "--out", str(tmp_path)], "is not empty", "--resume")


def test_resuming_an_empty_folder_is_refused_before_torch_loads(tmp_path):
    assert_one_line_fast(["train", "--out", str(tmp_path / "none"), "--resume"], "nothing to resume")


@pytest.mark.parametrize("command", ["eval", "render"])
def test_a_missing_checkpoint_is_refused_before_torch_loads(command, tmp_path):
    assert_one_line_fast([command, "--checkpoint", str(tmp_path / "runs" / "nope")], "checkpoint not found")


def test_a_missing_config_file_is_refused_before_torch_loads(tmp_path):
    assert_one_line_fast(["rollout", "--config", str(tmp_path / "no.toml")], "config file not found")


def test_a_budget_below_one_iteration_is_refused_with_the_iteration_size(tmp_path):
    assert_one_line_fast(["train", "--steps", "2e2", "--out", str(tmp_path / "r")],
                         "less than one iteration", "256 x 32 = 8,192", "--steps 8192 or more")


def test_a_budget_that_is_no_whole_number_of_iterations_says_what_it_runs(tmp_path, capsys):
    assert main(["train", "--algo", "mappo", "--steps", "50", "--out", str(tmp_path / "r"), *TINY, *SMALL]) == 0
    err = capsys.readouterr().err
    assert "training 2 iterations, 80 world-steps per replica" in err


# ------------------------------------------------------------------ help
def test_train_help_shows_the_everyday_flags_and_points_to_help_all():
    res = run_cli("train", "--help")
    assert res.returncode == 0
    assert "--steps" in res.stdout and "--help-all" in res.stdout
    assert "  --lanes-in" not in res.stdout and "  --tanh" not in res.stdout
    assert len(res.stdout.splitlines()) < 150
    full = run_cli("train", "--help-all")
    assert full.returncode == 0 and "  --lanes-in" in full.stdout and "  --tanh" in full.stdout


# ------------------------------------------------------------------ eval
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "run"
    assert main(["train", "--algo", "mappo", "--steps", "80", "--out", str(out), *TINY, *SMALL]) == 0
    return out  # 2 iterations: the 10-step episodes end in the second


def test_eval_is_deterministic_by_default_and_says_so(tiny_run, tmp_path, capsys):
    js = tmp_path / "e.json"
    assert main(["eval", "--checkpoint", str(tiny_run), "--episodes", "4", "--json", str(js)]) == 0
    assert "deterministic actions" in capsys.readouterr().out
    assert json.loads(js.read_text())["deterministic"] is True


def test_eval_samples_with_stochastic_and_still_takes_deterministic(tiny_run, tmp_path, capsys):
    js = tmp_path / "e.json"
    assert main(["eval", "--checkpoint", str(tiny_run), "--episodes", "4", "--stochastic", "--json", str(js)]) == 0
    assert "sampled actions" in capsys.readouterr().out
    assert json.loads(js.read_text())["deterministic"] is False
    assert main(["eval", "--checkpoint", str(tiny_run), "--episodes", "4", "--deterministic", "--json", str(js)]) == 0
    assert json.loads(js.read_text())["deterministic"] is True


def rows_of(table: str) -> set[str]:
    return {line.split()[0] for line in table.splitlines() if line.strip()}


def test_eval_shows_the_altitude_and_los_rows_only_where_their_model_is_on(capsys):
    assert main(["eval", "--policy", "hover", "--episodes", "4", *SMALL]) == 0
    rows = rows_of(capsys.readouterr().out)
    assert "return" in rows and "p_los" not in rows and "altitude_m" not in rows
    assert main(["eval", "--policy", "hover", "--episodes", "4", *SMALL, "--set", "channel=a2g"]) == 0
    rows = rows_of(capsys.readouterr().out)
    assert "p_los" in rows and "altitude_m" not in rows
    assert main(["eval", "--policy", "hover", "--episodes", "4", *SMALL, "--set", "altitude_mode=action"]) == 0
    rows = rows_of(capsys.readouterr().out)
    assert "altitude_m" in rows and "p_los" not in rows


# ------------------------------------------------------------------ the run's curve and progress
def test_one_seed_curve_has_no_mean_of_one_seeds(tiny_run, monkeypatch):
    import matplotlib.axes

    from tirelay.train.logger import plot_learning_curve

    labels = []
    real = matplotlib.axes.Axes.plot
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, *a, **k: (labels.append(k.get("label")), real(self, *a, **k))[1])
    plot_learning_curve(tiny_run)
    assert labels and not any("mean of" in str(x) for x in labels)
    assert "training, seed 0" in labels


def test_resumed_progress_starts_from_the_last_logged_return(tmp_path):
    from tirelay.train.logger import last_logged_return

    csv = tmp_path / "metrics.csv"
    csv.write_text("iteration,seed,return_mean\n1,0,\n2,0,300\n2,1,310\n3,0,\n3,1,\n")
    assert last_logged_return(csv) == pytest.approx(305.0)
    assert last_logged_return(tmp_path / "absent.csv") != last_logged_return(tmp_path / "absent.csv")  # NaN


def test_the_progress_bar_never_shows_ret_nan(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["--algo", "mappo", *TINY[:-1], *SMALL]
    assert main(["train", "--steps", "80", "--out", str(out), *argv]) == 0  # episodes of 10 steps end in iteration 2
    assert main(["train", "--out", str(out), "--resume", "--steps", "120"]) == 0
    err = capsys.readouterr().err
    assert "ret=" in err and "ret=nan" not in err
