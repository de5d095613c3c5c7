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


# ------------------------------------------------------------------ help, numbers, errors
HEAVY = ("torch", "taichi")


@pytest.mark.parametrize("argv", [["--help"], ["train", "--help"], ["eval", "--help"], ["render", "--help"],
                                  ["sweep", "--help"], ["bench", "train", "--help"], ["config", "fields"]])
def test_help_imports_neither_torch_nor_taichi(argv):
    import subprocess
    import sys

    code = ("import sys\nfrom tirelay.cli import main\ntry:\n    main(%r)\nexcept SystemExit:\n    pass\n"
            "print('HEAVY', *[m for m in %r if m in sys.modules])" % (argv, HEAVY))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "HEAVY"


def test_every_option_of_every_command_has_help_and_states_its_default_once():
    import argparse

    from tirelay.cli import build_parser

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from walk(sub, path + [name])
            elif action.option_strings and action.dest != "help":
                yield path, action

    seen = 0
    for path, action in walk(build_parser(), []):
        where = f"tirelay {' '.join(path)} {action.option_strings[0]}"
        assert action.help, where
        assert action.help.lower().count("(default") <= 1, where
        seen += 1
    assert seen > 100  # every train field is a flag


@pytest.mark.parametrize("text,value", [("1000", 1000), ("1_000", 1000), ("1e3", 1000), ("2E2", 200),
                                        ("2_000_000", 2_000_000), ("3e+2", 300), ("1.5e5", 150_000), ("2.5e2", 250),
                                        ("1.0", 1), ("1_000.5e1", 10_005), ("50e-1", 5),
                                        ("1.234567890123456789e18", 1_234_567_890_123_456_789)])
def test_counts_take_any_notation_of_a_whole_number(text, value):
    from tirelay.cli.options import count

    assert count(text) == value


def test_a_count_flag_takes_a_whole_number_in_scientific_notation(tmp_path):
    from tirelay.cli import build_parser

    args = build_parser().parse_args(["train", "--out", str(tmp_path), "--steps", "1.5e5", "--worlds", "2.5e2"])
    assert (args.steps, args.worlds) == (150_000, 250)


@pytest.mark.parametrize("argv", [["rollout", "--steps", "2.55e1"], ["rollout", "--worlds", "1.5"],
                                  ["train", "--out", "x", "--steps", "2.5e-1"], ["render", "--steps", "1__0"],
                                  ["bench", "env", "--worlds", "4k"], ["sweep", "fig3", "--jobs", "0"],
                                  ["rollout", "--steps", "nan"], ["rollout", "--steps", "1e400"]])
def test_non_integer_counts_are_refused_with_the_value(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"got {argv[-1]!r}" in err and "Traceback" not in err


def test_a_misspelt_field_names_the_closest_ones_on_one_line(capsys):
    assert main(["rollout", "--set", "n_grond=4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == ("tirelay rollout: error: unknown RelayConfig field 'n_grond' (did you mean n_ground?); "
                   "`tirelay config fields` lists them all")


def test_config_fields_lists_both_configs_with_defaults_and_meanings(capsys):
    assert main(["config", "fields", "nfz"]) == 0
    out = capsys.readouterr().out
    assert "RelayConfig" in out and "TrainConfig" in out and "shaping_nfz" in out
    line = next(x for x in out.splitlines() if x.split()[:1] == ["obs_nfz"])
    assert line.split()[1] == "4" and "Nearest NFZs" in line


def test_config_show_prints_a_config_file_that_reads_back(tmp_path, capsys):
    from tirelay.config import RelayConfig

    assert main(["config", "show", "--set", "n_uavs=5", "--set", "n_nfz=[1,4]"]) == 0
    p = tmp_path / "c.toml"
    p.write_text(capsys.readouterr().out)
    assert RelayConfig.from_toml(p) == RelayConfig(n_uavs=5, n_nfz=(1, 4))


def test_ray_failures_are_one_line_with_the_fix(monkeypatch):
    import types

    from tirelay.train.experiments.sweep import SweepError
    from tirelay.train.experiments.sweep_exec import connect_ray

    class AuthenticationError(Exception):
        pass

    def refuse(**kw):
        raise AuthenticationError("Token authentication is enabled but no token was found.\n  (30 more lines)")

    with pytest.raises(SweepError) as e:
        connect_ray(types.SimpleNamespace(init=refuse), "10.0.0.5:6379")
    msg = str(e.value)
    assert "\n" not in msg and "'10.0.0.5:6379'" in msg
    assert "ray get-auth-token" in msg and "RAY_AUTH_TOKEN" in msg and "RAY_AUTH_MODE=disabled" in msg

    def unreachable(**kw):
        raise ConnectionError("Could not find any running Ray instance.\nmore")

    with pytest.raises(SweepError) as e:
        connect_ray(types.SimpleNamespace(init=unreachable), "auto")
    assert "\n" not in str(e.value) and "cannot connect to a Ray cluster at 'auto'" in str(e.value)
    assert "ray start --head" in str(e.value)


def test_the_package_imports_from_the_folder_that_holds_a_checkout_named_tirelay(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "tirelay").symlink_to(root, target_is_directory=True)  # the clone, seen from its parent
    code = ("from tirelay import RelayConfig\nimport tirelay.train.config, tirelay.kernels\n"
            "print(RelayConfig().n_uavs, tirelay.train.config.TrainConfig().algo)")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["3", "mixgreedy"]
