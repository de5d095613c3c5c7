"""The heuristic residual (`--residual R`, train/networks/actions.py): a zero correction is the heuristic,
a correction shifts the heuristic's plan by R x a x half its range, and the policy is the same in
training rollouts, the evaluation curve and `tirelay eval`."""

from __future__ import annotations

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import HeuristicPolicy
from tirelay.train.checkpoint import TrainedPolicy
from tirelay.train.config import TrainConfig
from tirelay.train.eval_curve import CURVE_SEED, EvalCurve
from tirelay.train.evaluate import evaluate
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.networks.actions import ActionMap, residual_half_range

ENV = RelayConfig(n_uavs=3, n_ground=5, max_steps=12)
BASE = dict(algo="mappo", worlds=8, rollout_steps=6, epochs=1, minibatches=1, hidden=16, steps=8 * 6 * 2,
            features="rich", residual=0.3)


def zero_correction(learner: MAPPO) -> None:
    with torch.no_grad():
        for p in learner.actor.parameters():
            p.zero_()


def test_a_zero_shift_is_the_heuristic_bit_for_bit():
    env = RelayEnv(ENV, 6, seed=3)
    for _ in range(5):
        plain = HeuristicPolicy(ENV)(env)
        shifted = HeuristicPolicy(ENV)(env, shift=torch.zeros(6, 3, ENV.act_dim))
        assert torch.equal(plain, shifted)
        env.step(plain)


def test_a_power_correction_moves_the_heuristic_power_by_r_times_half_the_range():
    env = RelayEnv(ENV, 16, seed=5)
    obs = env.obs
    a = torch.zeros(16, 3, ENV.act_dim)
    a[..., 2] = -0.5
    base = HeuristicPolicy(ENV)(env)
    act = ActionMap(ENV, residual=0.3)(a, obs, env)
    want = base[..., 2] - 0.5 * 0.3 * residual_half_range(ENV)[2]
    free = (base[..., 2] < ENV.power_max_dbm - 1.0) & (want > ENV.power_min_dbm)  # no clamp, no battery cap
    assert free.sum() > 10
    assert torch.allclose(act[..., 2][free], want[free], atol=1e-4)
    assert torch.equal(act[..., :2], base[..., :2])  # the plan's position is untouched


def test_a_target_correction_steers_the_uavs_toward_the_shifted_plan():
    env = RelayEnv(ENV, 16, seed=7)
    a = torch.zeros(16, 3, ENV.act_dim)
    a[..., 0] = 1.0  # every target shifted east by 0.3 x 0.5 map units
    base = HeuristicPolicy(ENV)(env)
    act = ActionMap(ENV, residual=0.3)(a, env.obs, env)
    assert bool((act[..., 0] >= base[..., 0] - 1e-6).all()) and bool((act[..., 0] > base[..., 0] + 1e-3).any())


def test_an_untrained_correction_evaluates_as_the_heuristic_everywhere_the_policy_runs():
    learner = MAPPO(ENV, TrainConfig(**BASE))
    zero_correction(learner)
    heuristic = evaluate(ENV, lambda s: HeuristicPolicy(ENV), 16).summary()["return"]
    residual = evaluate(ENV, lambda s: TrainedPolicy(learner.actor, ENV), 16).summary()["return"]
    assert residual == heuristic  # tirelay eval / render
    curve = EvalCurve(16)(learner)["eval_return"]
    want = evaluate(ENV, lambda s: HeuristicPolicy(ENV), 16, seed=CURVE_SEED).summary()["return"]["mean"]
    assert curve.item() == pytest.approx(want, rel=1e-5)  # the evaluation curve


def test_training_rollouts_act_through_the_residual():
    learner = MAPPO(ENV, TrainConfig(**BASE))
    zero_correction(learner)
    with torch.no_grad():
        learner.actor.log_std.fill_(-30.0)  # no exploration noise: the rollout plays the heuristic
    reference = RelayEnv(ENV, 8, seed=0)
    learner.collect()
    ref_reward = torch.zeros(6, 8)
    for t in range(6):
        ref_reward[t] = reference.step(HeuristicPolicy(ENV)(reference)).reward
    assert torch.allclose(learner.ro.reward[0], ref_reward, atol=1e-6)


def test_residual_is_refused_where_it_has_no_meaning():
    with pytest.raises(ValueError, match="residual applies to mixgreedy and mappo"):
        TrainConfig(algo="masac", residual=0.3)
    with pytest.raises(ValueError, match="residual must be in"):
        TrainConfig(residual=-1.0)
