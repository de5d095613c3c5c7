"""MAPPO learns: on a small scenario its evaluated return clearly beats the random policy."""

from __future__ import annotations

import pytest

from tirelay.config import RelayConfig
from tirelay.policies import make_policy
from tirelay.train.checkpoint import TrainedPolicy, replica_actor
from tirelay.train.config import TrainConfig
from tirelay.train.evaluate import evaluate
from tirelay.train.learners.mappo import MAPPO

SMALL = RelayConfig(n_uavs=2, n_ground=3, max_steps=50)


@pytest.mark.slow
def test_mappo_beats_random_by_a_clear_margin_after_100k_world_steps():
    # ~7 s: 100k world-steps (31 iterations of 25 steps x 128 worlds); the evaluated return is
    # ~90-100 against random's ~49 (measured over seeds 0-3)
    tc = TrainConfig(algo="mappo", steps=100_000, worlds=128, rollout_steps=25, seed=0)
    learner = MAPPO(SMALL, tc)
    while learner.env_steps < tc.steps:
        learner.iterate()
    payload = {"env_config": SMALL.to_dict(), "train_config": tc.to_dict(),
               "learner": {"actor": learner.actor.state_dict()}}
    actor = replica_actor(payload, 0)
    trained = evaluate(SMALL, lambda s: TrainedPolicy(actor, SMALL, deterministic=True, seed=s), 400).summary()
    random = evaluate(SMALL, lambda s: make_policy("random", SMALL, seed=s), 400).summary()
    margin = trained["return"]["mean"] - random["return"]["mean"]
    assert margin > 25.0, (trained["return"], random["return"])
