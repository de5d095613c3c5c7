"""MADDPG and MASAC learn: on a small scenario each one's evaluated return clearly beats random."""

from __future__ import annotations

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.policies import make_policy
from tirelay.train.algos import make_learner, offpolicy_replica_actor
from tirelay.train.checkpoint import TrainedPolicy
from tirelay.train.config import TrainConfig
from tirelay.train.evaluate import evaluate

SMALL = RelayConfig(n_uavs=2, n_ground=3, max_steps=50)


@pytest.fixture
def one_thread():
    """Small batched matmuls run fastest on one thread, and far faster when other jobs hold the cores."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.slow
@pytest.mark.parametrize("algo, margin", [("maddpg", 20.0), ("masac", 30.0)])
def test_an_off_policy_baseline_beats_random_by_a_clear_margin(algo, margin, one_thread):
    # 50k world-steps per learner: 15-25 s each on the 2-core CI machine
    tc = TrainConfig(algo=algo, steps=50_000, worlds=32, rollout_steps=25, batch_size=256, warmup_steps=2_000, seed=0)
    learner = make_learner(SMALL, tc)
    while learner.env_steps < tc.steps:
        learner.iterate()
    actor = offpolicy_replica_actor({"learner": learner.state_dict()}, SMALL, tc, 0)
    trained = evaluate(SMALL, lambda s: TrainedPolicy(actor, SMALL, deterministic=True, seed=s), 400).summary()
    random = evaluate(SMALL, lambda s: make_policy("random", SMALL, seed=s), 400).summary()
    assert trained["return"]["mean"] - random["return"]["mean"] > margin, (trained["return"], random["return"])
