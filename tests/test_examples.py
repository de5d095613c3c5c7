"""Every file in docs/examples/ is an example a user copies, and runs here at tiny sizes."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from tirelay.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
TESTED = {"own_policy.py", "trained_policy.py", "scenario.toml", "sweep.toml", "torchrl_mappo.py"}


def load(name: str):
    spec = importlib.util.spec_from_file_location(name.removesuffix(".py"), EXAMPLES / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested_here():
    assert {p.name for p in EXAMPLES.iterdir() if p.is_file()} == TESTED


def test_your_own_policy_runs_on_the_batched_env(capsys):
    results = load("own_policy.py").main(["--worlds", "8", "--max-steps", "20"])
    assert set(results) == {"chase a platform", "heuristic"}
    assert all(math.isfinite(r) for r in results.values())
    assert "chase a platform: return" in capsys.readouterr().out


def test_a_trained_policy_loads_from_python_and_runs_on_another_config(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--algo", "mappo", "--steps", "40", "--worlds", "8", "--rollout-steps", "5", "--epochs", "1",
                 "--hidden", "8", "--no-progress", "--out", str(run), "--set", "max_steps=10"]) == 0
    ret = load("trained_policy.py").main([str(run), "--worlds", "4"])
    assert math.isfinite(ret)
    assert "with 13 blocking zones" in capsys.readouterr().out


def test_the_scenario_file_is_a_valid_world_and_training_run(capsys):
    from tirelay.config import RelayConfig
    from tirelay.train.config import TrainConfig, read_run_config

    path = EXAMPLES / "scenario.toml"
    env, table = read_run_config(path)
    assert env == RelayConfig.from_toml(path)
    assert (env.n_uavs, env.n_nfz, env.channel, env.altitude_mode) == (4, (2, 6), "a2g", "action")
    assert TrainConfig.from_dict(table).algo == "mappo"
    assert main(["rollout", "--config", str(path), "--worlds", "4", "--steps", "10", "--set", "max_steps=10"]) == 0
    assert "altitude_m" in capsys.readouterr().out


def test_the_sweep_file_plans_every_budget(tmp_path, capsys):
    path = EXAMPLES / "sweep.toml"
    for budget in ("quick", "tiny"):
        assert main(["sweep", str(path), "--budget", budget, "--dry-run", "--out", str(tmp_path / budget)]) == 0
        out = capsys.readouterr().out
        assert "4 runs" in out and "algo=mixgreedy,n_nfz=9" in out
    assert not any(tmp_path.iterdir())  # a dry run writes nothing


def test_the_torchrl_mappo_example_trains():
    pytest.importorskip("torchrl")
    import torch

    example = load("torchrl_mappo.py")
    out = example.train("tirelay", iterations=3, worlds=16, steps=8, epochs=2, minibatches=2, max_steps=12,
                        log=lambda *_: None)
    assert [h["frames"] for h in out["history"]] == [128, 256, 384]
    assert all(torch.isfinite(torch.tensor(h["loss"])) for h in out["history"])
    policy, _ = out["modules"]
    torch.manual_seed(0)
    fresh, _ = example.build(example.make_env("tirelay", 16, 0, 12))  # the same initial weights
    moved = [not torch.equal(a, b) for a, b in zip(policy.parameters(), fresh.parameters(), strict=True)]
    assert any(moved)  # the loss trained the actor
