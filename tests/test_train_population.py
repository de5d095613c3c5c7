"""A replica trained inside a population ends where the same seed trained alone ends."""

from __future__ import annotations

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.learners.pretrain import pretrain

# max_steps=10 so the three iterations cross truncations; destroy mode and small batteries
# add terminations and dead UAVs (death masking)
ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=10, nfz_mode="destroy", n_nfz=6, battery_mah=400.0)
BASE = dict(worlds=16, rollout_steps=8, epochs=2, minibatches=2, hidden=16, steps=10_000, eps=0.5)


def run(tc: TrainConfig, iterations: int = 3):
    learner = MAPPO(ENV, tc)
    if tc.pretrain != "none":  # what the runner does before the first iteration
        pretrain(learner)
    metrics = [learner.iterate() for _ in range(iterations)]
    return learner, metrics


@pytest.mark.parametrize("variant", [
    dict(eps_correction="mixture"),
    dict(eps_correction="drop", share_policy=True, critic_per_agent=True),
    dict(eps_correction="none", algo="mixgreedy", anneal_lr=True),
    dict(algo="mappo", eps=None, features="rich", shaping=2.0, pretrain="heuristic", pretrain_worlds=8,
         pretrain_epochs=2, pretrain_rounds=2),
    dict(algo="mappo", eps=None, encoder="set", critic_per_agent=True),
])
def test_a_population_replica_equals_its_solo_run(variant):
    pop, pop_m = run(TrainConfig(**{**BASE, **variant}, seeds=3, seed=4))
    solo, solo_m = run(TrainConfig(**{**BASE, **variant}, seeds=1, seed=5))  # replica 1 of the population
    k_a = 1 if pop.actor.shared else ENV.n_uavs
    for p_pop, p_solo in zip(pop.actor.parameters(), solo.actor.parameters(), strict=True):
        torch.testing.assert_close(p_pop[k_a:2 * k_a], p_solo, rtol=1e-5, atol=1e-6)
    k_c = pop.n_critics
    for p_pop, p_solo in zip(pop.critic.parameters(), solo.critic.parameters(), strict=True):
        torch.testing.assert_close(p_pop[k_c:2 * k_c], p_solo, rtol=1e-5, atol=1e-6)
    for mp, ms in zip(pop_m, solo_m):
        for key in ("return_mean", "policy_loss", "value_loss", "approx_kl"):
            torch.testing.assert_close(mp[key][1], ms[key][0], rtol=1e-4, atol=1e-6, equal_nan=True)
    assert int(solo.done.sum()) > 0 and not bool(solo.ro.alive.all())  # truncations and deaths happened


def test_replicas_of_a_population_differ():
    pop, _ = run(TrainConfig(**BASE, seeds=2, seed=0), iterations=1)
    w = pop.actor.mlp.weights[0]
    assert not torch.allclose(w[0], w[ENV.n_uavs])


def test_rows_read_each_members_own_rows_and_refuse_other_shapes():
    from tirelay.train.networks.nets import Rows

    x = torch.arange(2 * 5 * 3, dtype=torch.float32).view(2, 5, 3)  # member p, row r: values 15p + 3r + k
    idx = torch.tensor([[4, 0], [1, 1]])
    rows = Rows(idx, 5)
    assert torch.equal(rows(x), torch.stack([x[0, [4, 0]], x[1, [1, 1]]]))
    assert torch.equal(rows(x[..., 0]), torch.stack([x[0, [4, 0], 0], x[1, [1, 1], 0]]))
    with pytest.raises(ValueError, match=r"rows of \(2, 5, \.\.\.\) tensors"):
        rows(torch.zeros(2, 6, 3))
