"""The train/eval/bench commands: flags map to TrainConfig fields, clear errors, the run folder's files."""

from __future__ import annotations

import json

import pytest
import torch

from tirelay.cli import build_parser, main
from tirelay.config import field_docs
from tirelay.train.config import TrainConfig, read_run_config

SMALL = ["--set", "n_uavs=2", "--set", "n_ground=3", "--set", "max_steps=10"]
TINY = ["--worlds", "8", "--rollout-steps", "5", "--epochs", "1", "--hidden", "8", "--no-progress"]


def test_every_train_config_field_has_a_flag_and_a_docstring():
    parser = build_parser()
    train = parser._subparsers._group_actions[0].choices["train"]
    dests = {a.dest for a in train._actions}
    for name in TrainConfig.__dataclass_fields__:
        assert name in dests, name
        assert field_docs(TrainConfig).get(name), name


def test_train_writes_the_run_folder_and_refuses_to_overwrite_it(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--algo", "mixgreedy", "--steps", "1e2", "--seeds", "2", "--out", str(out),
            "--no-share-policy", "--eps-correction", "mixture", *TINY, *SMALL]
    assert main(argv) == 0
    for name in ("config.toml", "metrics.csv", "checkpoint.pt", "learning_curve.png"):
        assert (out / name).exists(), name
    env, table = read_run_config(out / "config.toml")
    assert env.n_uavs == 2 and env.max_steps == 10
    tc = TrainConfig.from_dict(table)
    assert (tc.steps, tc.seeds, tc.worlds, tc.eps, tc.eps_correction) == (100, 2, 8, 0.97, "mixture")
    lines = (out / "metrics.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 3  # header + 3 iterations x 2 seeds
    capsys.readouterr()
    assert main(argv) == 2
    assert "not empty" in capsys.readouterr().err
    # --resume of a finished run with a larger budget continues it
    assert main(["train", "--out", str(out), "--resume", "--steps", "200", "--no-progress"]) == 0
    assert len((out / "metrics.csv").read_text().splitlines()) == 1 + 2 * 5


def test_tensorboard_without_the_package_is_a_clear_error(tmp_path, capsys):
    try:
        import tensorboard  # noqa: F401
        pytest.skip("tensorboard is installed here")
    except ImportError:
        pass
    assert main(["train", "--steps", "40", "--out", str(tmp_path / "tb"), "--tensorboard", *TINY, *SMALL]) == 2
    assert "needs the tensorboard package" in capsys.readouterr().err


def test_tensorboard_events_hold_every_metrics_column_the_curve_and_the_config(tmp_path):
    pytest.importorskip("tensorboard")
    import csv
    import math

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "tb"
    argv = ["train", "--algo", "mappo", "--steps", "120", "--seeds", "2", "--eval-every", "2", "--out", str(out),
            "--tensorboard", *TINY, *SMALL]
    assert main(argv) == 0
    acc = EventAccumulator(str(out / "tensorboard"), size_guidance={"scalars": 0, "images": 0, "tensors": 0})
    acc.Reload()
    scalars = {tag: {e.step: e.value for e in acc.Scalars(tag)} for tag in acc.Tags()["scalars"]}
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    checked = 0
    for row in rows:
        step = int(row["env_steps"])
        for col, text in row.items():
            if col in ("seed", "env_steps") or text == "":
                continue
            tag = col if col in ("iteration", "wall_s", "sps") else f"seed{row['seed']}/{col}"
            assert math.isclose(scalars[tag][step], float(text), rel_tol=1e-5, abs_tol=1e-6), (tag, step)
            checked += 1
    assert checked > 100 and "seed1/eval_return" in scalars and "seed0/approx_kl" in scalars
    (image,) = acc.Images("learning_curve")
    assert image.step == 120 and image.width > 100
    config = acc.Tensors("config/text_summary")[0].tensor_proto.string_val[0].decode()
    assert config == "```toml\n" + (out / "config.toml").read_text() + "\n```"


def test_eval_of_builtin_policies_writes_json_with_confidence_intervals(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", "random", "hover", "--episodes", "20", "--json", str(out), *SMALL]) == 0
    data = json.loads(out.read_text())
    for name in ("random", "hover"):
        r = data["metrics"][name]["return"]
        assert r["n"] == 20 and r["ci95"] > 0
        assert {"coverage", "connectivity", "energy_mah", "nfz_violations", "r_comm"} <= set(data["metrics"][name])


def test_eval_of_a_checkpoint_on_other_nfz_counts_and_all_replicas(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "mappo", "--steps", "40", "--seeds", "2", "--out", str(out), *TINY, *SMALL]) == 0
    js = tmp_path / "e.json"
    assert main(["eval", "--checkpoint", str(out), "--replica", "all", "--episodes", "10", "--set", "n_nfz=13",
                 "--deterministic", "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    assert data["config"]["n_nfz"] == 13 and len(data["metrics"]) == 2
    assert data["across_replicas"]["return"]["n"] == 2
    assert main(["eval", "--checkpoint", str(out), "--seed", "1", "--episodes", "4"]) == 2
    assert "training seeds" in capsys.readouterr().err


def test_bad_flag_values_are_reported_with_the_value(tmp_path, capsys):
    assert main(["train", "--steps", "100", "--out", str(tmp_path / "x"), "--eps", "1.5", *TINY]) == 2
    assert "eps must be in [0, 1], got 1.5" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--steps", "2.5", "--out", str(tmp_path / "y")])


@pytest.mark.slow
def test_bench_train_reports_the_time_split(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "train", "--seeds", "1", "2", "--iterations", "1", "--seconds", "0", "--worlds", "8",
                 "--json", str(out), *SMALL]) == 0
    results = json.loads(out.read_text())["results"]
    assert [r["seeds"] for r in results] == [1, 2]
    for r in results:
        assert r["world_steps_per_s"] > 0
        assert abs(sum(r["share"].values()) - 1.0) < 0.05  # env + policy + update is the whole iteration
    assert "rollout policy" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["masac", "maddpg"])
def test_bench_train_measures_the_off_policy_learners_on_two_threads(tmp_path, capsys, algo):
    out = tmp_path / "bench.json"
    before = torch.get_num_threads()
    try:
        assert main(["bench", "train", "--algo", algo, "--seeds", "1", "--iterations", "1", "--seconds", "0",
                     "--worlds", "8", "--threads", "2", "--json", str(out), *SMALL]) == 0
    finally:
        torch.set_num_threads(before)
    (r,) = json.loads(out.read_text())["results"]
    assert r["algo"] == algo and r["world_steps_per_s"] > 0 and r["efficiency"] is None
    assert r["torch_threads"] == 2 and r["update_lanes"] == 1  # intra-op threads, no lanes
    assert f"no FLOP and roofline account for {algo}" in capsys.readouterr().out


def test_a_preset_sits_under_explicit_flags(tmp_path):
    out = tmp_path / "strong"
    argv = ["train", "--preset", "strong", "--algo", "mixgreedy", "--lr", "3e-4", "--steps", "50", "--out", str(out),
            "--pretrain-worlds", "4", "--pretrain-epochs", "1", *TINY, *SMALL]
    assert main(argv) == 0
    tc = TrainConfig.from_dict(read_run_config(out / "config.toml")[1])
    assert (tc.algo, tc.lr) == ("mixgreedy", 3e-4)  # the flags win
    assert (tc.features, tc.pretrain, tc.shield, tc.critic_lr, tc.log_std_init) == ("rich", "heuristic", True, 1e-3, -1.0)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--preset", "nope", "--out", str(tmp_path / "x")])


def test_set_takes_train_fields_too_in_train_and_refuses_them_elsewhere(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--algo", "mappo", "--steps", "40", "--out", str(out), "--set", "lr=0.002", "--set", "hidden=8",
            "--eval-every", "0", *TINY, *SMALL]
    assert main(argv) == 0
    env, table = read_run_config(out / "config.toml")
    assert table["lr"] == 0.002 and table["hidden"] == 8 and env.n_uavs == 2
    assert main(["rollout", "--set", "lr=0.002"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "tirelay rollout: error: lr is a TrainConfig field: it sets how `tirelay train` learns, not the world this "
        "command runs")


def test_threads_auto_takes_a_second_thread_only_on_an_idle_machine(monkeypatch):
    import os

    from tirelay.train import runner

    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.5, 0.5))
    assert runner.resolve_threads(-1) == 2
    monkeypatch.setattr(os, "getloadavg", lambda: (1.3, 1.0, 1.0))  # another job on the cores
    assert runner.resolve_threads(-1) == 1
    assert runner.resolve_threads(1) == 1 and runner.resolve_threads(0) == 0
    args = build_parser().parse_args(["train", "--out", "x", "--threads", "auto"])
    assert args.threads == -1 and TrainConfig(threads=args.threads).threads == -1
