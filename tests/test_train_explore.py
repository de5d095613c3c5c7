"""Mix-Greedy exploration: the ε schedule, the share of replaced actions, the behaviour density."""

from __future__ import annotations

import math

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig
from tirelay.train.learners.explore import behaviour_log_prob
from tirelay.train.networks.nets import gaussian_log_prob

SMALL_ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=50)


def test_mixture_log_density_equals_the_direct_computation():
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(500, 3, generator=g) * 0.5
    log_std = torch.randn(500, 3, generator=g) * 0.3 - 0.5
    a = torch.randn(500, 3, generator=g) * 0.8  # some fall outside the box [-1, 1]^3
    for eps in (0.0, 0.05, 0.5, 0.97):
        got = behaviour_log_prob(gaussian_log_prob(a, mean, log_std), a, eps)
        normal = torch.distributions.Normal(mean.double(), log_std.double().exp())
        pi = normal.log_prob(a.double()).sum(-1).exp()
        inside = ((a.abs() <= 1).all(-1)).double()
        want = torch.log(eps * inside / 8.0 + (1 - eps) * pi)
        torch.testing.assert_close(got.double(), want, rtol=1e-5, atol=1e-5)


def test_epsilon_decays_a_fixed_number_of_times_over_the_budget_down_to_its_floor():
    tc = TrainConfig(steps=1000, eps=0.9, eps_decay=0.5, eps_min=0.1, eps_decays=10)
    assert tc.eps_decay_every == 100
    assert tc.epsilon(0) == 0.9 and tc.epsilon(99) == 0.9
    assert tc.epsilon(100) == pytest.approx(0.45)
    assert tc.epsilon(250) == pytest.approx(0.225)
    assert tc.epsilon(999) == 0.1  # 0.9 * 0.5^9 is below the floor
    assert TrainConfig(algo="mappo").epsilon(0) == 0.0


def test_mappo_refuses_a_nonzero_epsilon():
    with pytest.raises(ValueError, match="mappo"):
        TrainConfig(algo="mappo", eps=0.3)


def test_share_of_replaced_actions_matches_epsilon_per_replica():
    from tirelay.train.learners.mappo import MAPPO

    eps = 0.3
    tc = TrainConfig(eps=eps, eps_decay=1.0, eps_min=0.0, worlds=128, seeds=2, rollout_steps=20, hidden=8,
                     layers=1, eps_correction="mixture")
    learner = MAPPO(SMALL_ENV, tc)
    learner.collect()
    rep = learner.ro.replaced.flatten(1).float()  # (S, N*T*W)
    n = rep.shape[1]
    bound = 4 * math.sqrt(eps * (1 - eps) / n)
    for s in range(2):
        assert abs(float(rep[s].mean()) - eps) < bound, (s, float(rep[s].mean()))
    # replaced actions are uniform over the box: inside it, centred, variance 1/3
    a = learner.ro.act[learner.ro.replaced]
    assert bool((a.abs() <= 1).all())
    assert float(a.mean().abs()) < 0.03 and abs(float(a.var()) - 1 / 3) < 0.03
    # and the recorded behaviour density is the mixture at this ε
    # written out: U = 1/8 on the box [-1, 1]^3 (every recorded action here is inside it)
    inside = (learner.ro.act.abs() <= 1).all(-1)
    want = torch.log(eps / 8 + (1 - eps) * learner.ro.logp.double().exp()).float()
    torch.testing.assert_close(learner.ro.logb[inside], want[inside], rtol=1e-5, atol=1e-5)
