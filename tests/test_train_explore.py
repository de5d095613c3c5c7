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


@pytest.mark.parametrize("share_policy", [False, True])
def test_rollout_log_densities_are_the_actors_at_the_recorded_observations(share_policy):
    from tirelay.train.learners.mappo import MAPPO

    tc = TrainConfig(eps=0.3, worlds=32, seeds=2, rollout_steps=12, hidden=8, layers=1, share_policy=share_policy)
    learner = MAPPO(SMALL_ENV, tc)
    learner.collect()
    ro, actor = learner.ro, learner.actor
    P = actor.pop
    with torch.no_grad():  # every step's density at once, from the recorded observations and actions
        mean = actor.mean(ro.obs.reshape(P, -1, ro.obs.shape[-1]))
        want = actor.log_prob(ro.act.reshape(P, -1, ro.act.shape[-1]), mean)
    torch.testing.assert_close(ro.logp.reshape(P, -1), want, rtol=1e-5, atol=1e-5)


def test_episode_metrics_average_exactly_the_episodes_that_finished():
    from tirelay.train.learners.mappo import MAPPO

    learner = MAPPO(RelayConfig(n_uavs=2, n_ground=3, max_steps=7),
                    TrainConfig(algo="mappo", worlds=8, seeds=2, rollout_steps=16, hidden=8, layers=1))
    finished = [[], []]  # per replica: the returns of the episodes that ended, seen at each step
    step = learner.env.step

    def watched_step(actions):
        out = step(actions)
        info = learner.env.info
        for s in range(2):
            done = info["done"].view(2, 8)[s]
            finished[s] += info["episode_return"].view(2, 8)[s][done].tolist()
        return out

    learner.env.step = watched_step
    learner.collect()
    metrics = learner.episode_metrics()
    for s in range(2):
        assert int(metrics["episodes"][s]) == len(finished[s]) == 2 * 8  # 16 steps of 7-step episodes
        assert float(metrics["return_mean"][s]) == pytest.approx(sum(finished[s]) / len(finished[s]), rel=1e-5)
