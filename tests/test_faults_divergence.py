"""A learner that diverges stops at that iteration with one line: which quantity, iteration,
replica and seed; the last checkpoint, finite and intact; what to change. The run then goes on
from that checkpoint with lower learning rates (they, and max_grad_norm, may change on resume)."""

from __future__ import annotations

import math
import re

import pytest
import torch

from tirelay.cli import main
from tirelay.config import RelayConfig
from tirelay.env import NonFiniteActions
from tirelay.train.algos import make_learner
from tirelay.train.checkpoint import load_checkpoint
from tirelay.train.config import TrainConfig, read_run_config
from tirelay.train.divergence import Diverged, actions_diverged, check_finite

SMALL = ["--set", "n_uavs=2", "--set", "n_ground=3", "--set", "max_steps=10"]
TINY = ["--worlds", "8", "--rollout-steps", "5", "--hidden", "8", "--no-progress"]
OFFPOLICY = ["--warmup-steps", "80", "--batch-size", "32", "--buffer-size", "2000"]


def stop_line(capsys) -> str:
    lines = [x for x in capsys.readouterr().err.strip().splitlines() if "loading torch and Taichi" not in x]
    assert len(lines) == 1, lines
    return lines[0]


def all_finite(tree) -> bool:
    if isinstance(tree, torch.Tensor):
        return not tree.is_floating_point() or bool(torch.isfinite(tree).all())
    if isinstance(tree, dict):
        return all(all_finite(v) for v in tree.values())
    if isinstance(tree, (list, tuple)):
        return all(all_finite(v) for v in tree)
    return True


@pytest.mark.parametrize("algo,rates,flags,lower", [
    ("mappo", ["--lr", "50", "--critic-lr", "50", "--epochs", "1"],
     "lower the learning rates (now lr 50, critic_lr 50) or clip the gradients harder (max_grad_norm, now 10), "
     "then continue with: tirelay train --out {out} --resume --lr 5 --critic-lr 5",
     ["--lr", "5e-4", "--critic-lr", "5e-4"]),
    ("masac", ["--pi-lr", "50", "--q-lr", "50", "--alpha-lr", "50", *OFFPOLICY],
     "lower the learning rates (now pi_lr 50, q_lr 50, alpha_lr 50) or clip the gradients harder (max_grad_norm, "
     "now 10), then continue with: tirelay train --out {out} --resume --pi-lr 5 --q-lr 5 --alpha-lr 5",
     ["--pi-lr", "5e-4", "--q-lr", "5e-4", "--alpha-lr", "5e-4"]),
], ids=["mappo", "masac"])
def test_a_huge_learning_rate_stops_with_one_line_and_a_finite_checkpoint_to_go_on_from(
        algo, rates, flags, lower, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", algo, "--steps", "1200", "--out", str(out), *rates, *TINY, *SMALL]) == 1
    line = stop_line(capsys)
    m = re.fullmatch(r"tirelay train: error: training diverged at iteration (\d+): (\S+) became (nan|inf|-inf) "
                     r"in replica 0 \(seed 0\); the last checkpoint, at iteration (\d+), is intact in (\S+); (.*)", line)
    assert m, line
    iteration, kept = int(m.group(1)), int(m.group(4))
    assert iteration < 30 and kept < iteration and m.group(5) == str(out / "checkpoint.pt")
    assert m.group(6) == flags.format(out=out)
    ckpt = load_checkpoint(out)
    assert ckpt["learner"]["iteration"] == kept and all_finite(ckpt["learner"])

    assert main(["train", "--out", str(out), "--resume", *lower, "--no-progress"]) == 0
    _, table = read_run_config(out / "config.toml")
    assert all(table[k[2:].replace("-", "_")] == 5e-4 for k in lower[::2])
    assert load_checkpoint(out)["learner"]["iteration"] == 30 and all_finite(load_checkpoint(out)["learner"])


def tiny_learner(algo: str = "mappo"):
    env = RelayConfig(n_uavs=2, n_ground=3, max_steps=10)
    tc = TrainConfig(algo=algo, seeds=2, seed=3, worlds=8, rollout_steps=5, epochs=1, hidden=8, steps=400)
    return make_learner(env, tc)


def metrics_of(learner) -> dict[str, list[float]]:
    return {k: [float(x) for x in v.tolist()] for k, v in learner.iterate().items()}


def test_a_nan_in_one_replicas_parameters_names_that_replica():
    learner = tiny_learner()
    metrics = metrics_of(learner)
    check_finite(learner, metrics)  # finite: nothing to say
    with torch.no_grad():
        p = next(learner.critic.parameters())
        p[1 * p.shape[0] // 2] = math.nan  # a member of replica 1
    with pytest.raises(Diverged) as e:
        check_finite(learner, metrics)
    assert (e.value.quantity, e.value.iteration, e.value.replica, e.value.seed) == ("critic parameters", 1, 1, 4)
    assert str(e.value) == "training diverged at iteration 1: critic parameters became nan in replica 1 (seed 4)"


def test_a_non_finite_loss_is_found_but_an_off_policy_warm_up_without_losses_is_not():
    learner = tiny_learner("masac")
    metrics = metrics_of(learner)  # warm-up (10,000 world-steps): no gradient update, NaN losses
    assert not learner.updated and math.isnan(metrics["value_loss"][0])
    check_finite(learner, metrics)
    learner.updated = True
    with pytest.raises(Diverged) as e:
        check_finite(learner, metrics)
    assert (e.value.quantity, e.value.replica) == ("policy_loss", 0)


def test_non_finite_actions_name_the_replica_of_their_world():
    learner = tiny_learner()
    e = actions_diverged(learner, NonFiniteActions(11, 1, [0.0, math.inf, 0.0]))  # world 11 = 8 + 3: replica 1
    assert str(e) == "training diverged at iteration 1: actions (world 11, uav_1) became inf in replica 1 (seed 4)"


def test_a_policy_whose_actions_are_not_finite_stops_with_one_line(monkeypatch, tmp_path, capsys):
    from tirelay.train.learners.mappo import MAPPO

    real = MAPPO.collect

    def overflowing(self):  # the actors' std turns NaN after the first check, just before the second rollout
        if self.iteration == 1:
            with torch.no_grad():
                self.actor.log_std.fill_(math.nan)
        return real(self)

    monkeypatch.setattr(MAPPO, "collect", overflowing)
    out = tmp_path / "run"
    assert main(["train", "--algo", "mappo", "--steps", "400", "--out", str(out), *TINY, *SMALL]) == 1
    line = stop_line(capsys)
    assert re.match(r"tirelay train: error: training diverged at iteration 2: actions \(world \d+, uav_\d\) became "
                    r"(nan|inf|-inf) in replica 0 \(seed 0\); the last checkpoint, at iteration 0, is intact", line), line
    assert "check_actions" not in line


def test_learning_rates_and_the_gradient_clip_may_change_on_resume_and_the_rest_may_not(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "mappo", "--steps", "80", "--out", str(out), *TINY, *SMALL]) == 0
    argv = ["train", "--out", str(out), "--resume", "--steps", "120", "--lr", "1e-4", "--critic-lr", "2e-4",
            "--max-grad-norm", "0.5", "--no-progress"]
    assert main(argv) == 0
    tc = TrainConfig.from_saved(load_checkpoint(out)["train_config"])
    assert (tc.lr, tc.critic_lr, tc.max_grad_norm, tc.steps) == (1e-4, 2e-4, 0.5, 120)
    assert main(["train", "--out", str(out), "--resume", "--hidden", "16", "--no-progress"]) == 2
    assert "hidden is 8 there, got 16" in capsys.readouterr().err
