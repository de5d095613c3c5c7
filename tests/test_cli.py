"""The tirelay command line: results printed and written as JSON, errors for people."""

import json

import pytest

from tirelay.cli import main


def test_rollout_prints_the_metrics_and_writes_the_same_numbers(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["rollout", "--policy", "hover", "--worlds", "8", "--steps", "20",
                 "--set", "max_steps=20", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["config"]["max_steps"] == 20
    ret = data["metrics"]["return"]
    assert ret["n"] == 8
    assert f"{ret['mean']:.3f}" in printed
    assert data["metrics"]["p_hover"]["mean"] == pytest.approx(1.0)  # hovering is penalised every step


def test_bad_override_is_an_error_message_not_a_traceback(capsys):
    assert main(["rollout", "--set", "n_uavs=0"]) == 2
    assert "n_uavs must be >= 1, got 0" in capsys.readouterr().err


def test_missing_config_file_is_reported(tmp_path, capsys):
    assert main(["rollout", "--config", str(tmp_path / "nope.toml")]) == 2
    assert "config file not found" in capsys.readouterr().err


def test_bench_env_reports_both_implementations(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bench", "env", "--worlds", "1", "4", "--seconds", "0.05", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert [r["worlds"] for r in data["results"]] == [1, 4]
    assert all(r["taichi_world_steps_per_s"] > 0 and r["reference_world_steps_per_s"] > 0 for r in data["results"])
    assert "cores" in data["machine"]


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "rollout" in capsys.readouterr().out
