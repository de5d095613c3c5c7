"""Checkpoints: resume continues a killed run exactly; bad files give clear errors; policies load."""

from __future__ import annotations

import csv

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train.checkpoint import CheckpointError, load_checkpoint, load_policy
from tirelay.train.config import TrainConfig
from tirelay.train.runner import train

ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=12)
TC = TrainConfig(worlds=16, seeds=2, rollout_steps=8, epochs=2, minibatches=2, hidden=16, steps=16 * 8 * 5,
                 checkpoint_every=2, eps=0.5, anneal_lr=True)


def rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_s", "sps")} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    d = tmp_path_factory.mktemp("full")
    learner = train(d, ENV, TC, progress=False)
    return d, learner


def test_resume_after_a_kill_gives_the_same_iterations_as_an_uninterrupted_run(tmp_path, uninterrupted):
    full_dir, full = uninterrupted
    killed = train(tmp_path, ENV, TC, progress=False, stop_after=3)  # last checkpoint: iteration 2
    assert killed.iteration == 3 and load_checkpoint(tmp_path)["learner"]["iteration"] == 2
    resumed = train(tmp_path, resume=True, progress=False)
    assert resumed.iteration == full.iteration == 5
    for a, b in zip(resumed.actor.parameters(), full.actor.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    for a, b in zip(resumed.critic.parameters(), full.critic.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert rows(tmp_path) == rows(full_dir)  # rows of iteration 3 from before the kill were replaced
    for a, b in zip(resumed.env.state_dict().values(), full.env.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert (tmp_path / "learning_curve.png").exists()


def test_a_non_empty_run_folder_is_not_overwritten_without_resume(uninterrupted):
    full_dir, _ = uninterrupted
    with pytest.raises(ValueError, match="not empty.*--resume"):
        train(full_dir, ENV, TC, progress=False)


def test_resume_refuses_to_change_what_defines_the_run(uninterrupted):
    full_dir, _ = uninterrupted
    with pytest.raises(ValueError, match="gamma is 0.99 there, got 0.5"):  # (learning rates may change)
        train(full_dir, resume=True, resume_changes={"gamma": 0.5}, progress=False)


@pytest.mark.parametrize("content", [b"", b"garbage, not a checkpoint", b"PK\x03\x04truncated zip"])
def test_a_corrupt_checkpoint_gives_a_clear_error(tmp_path, content):
    bad = tmp_path / "checkpoint.pt"
    bad.write_bytes(content)
    with pytest.raises(CheckpointError, match="not a tirelay checkpoint: corrupt"):
        load_checkpoint(bad)


def test_a_truncated_or_foreign_checkpoint_gives_a_clear_error(tmp_path, uninterrupted):
    full_dir, _ = uninterrupted
    data = (full_dir / "checkpoint.pt").read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="not a tirelay checkpoint: corrupt"):
        load_checkpoint(cut)
    foreign = tmp_path / "foreign.pt"
    torch.save({"model": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a tirelay training checkpoint"):
        load_checkpoint(foreign)


def test_the_cli_reports_a_corrupt_checkpoint_without_a_traceback(tmp_path, capsys):
    from tirelay.cli import main

    bad = tmp_path / "checkpoint.pt"
    bad.write_bytes(b"\x00" * 100)
    assert main(["eval", "--checkpoint", str(bad), "--episodes", "4"]) == 2
    err = capsys.readouterr().err
    assert "not a tirelay checkpoint" in err and "Traceback" not in err


def test_load_policy_acts_under_other_nfz_counts(uninterrupted):
    from tirelay.env import RelayEnv

    full_dir, full = uninterrupted
    policy, cfg = load_policy(full_dir, replica=1, deterministic=True)
    assert cfg == ENV
    for k in (0, 13):
        env = RelayEnv(cfg.replace(n_nfz=k), 8, seed=99)
        a = policy(env)
        assert a.shape == (8, 2, 3) and a.dtype == torch.float32
        low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
        assert bool(((a >= low) & (a <= high)).all())
        env.step(a)
    # the deterministic action is the replica's Gaussian mean, rescaled to the box
    env = RelayEnv(cfg, 4, seed=7)
    obs = env.obs.transpose(0, 1)
    mean = full.actor.mean(obs.reshape(-1, 4, obs.shape[-1]).repeat(2, 1, 1))[2:4].detach()
    want = low + (mean.clamp(-1, 1) + 1) / 2 * (high - low)
    torch.testing.assert_close(policy(env), want.transpose(0, 1))
