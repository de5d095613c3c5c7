"""MAPPO's update on lanes (issue 14): a minibatch's gradient split over threads is the gradient of
one thread up to summation order, runs are reproducible, and `threads` picks lanes for MAPPO only."""

from __future__ import annotations

import copy

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train import runner
from tirelay.train.algos import make_learner
from tirelay.train.config import TrainConfig
from tirelay.train.learners.mappo import MAPPO

# terminations and dead UAVs (death masking) and truncations within an iteration
ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=10, nfz_mode="destroy", n_nfz=6, battery_mah=400.0)
BASE = dict(worlds=16, rollout_steps=8, epochs=2, minibatches=2, hidden=16, steps=10_000, eps=0.5, seeds=2)


def minibatch_grads(learner: MAPPO) -> tuple[list[torch.Tensor], dict]:
    """The first minibatch's gradients of the current rollout, and its diagnostics."""
    with torch.no_grad():
        b = learner._training_batch()
    perm_c, perm_a = learner._permutations(b.obs.shape[1], b.state.shape[1])
    mb_c, mb_a = perm_c[:, : perm_c.shape[1] // 2], perm_a[:, : perm_a.shape[1] // 2]
    learner.opt.zero_grad(set_to_none=True)
    diag = learner._minibatch_grads(b, mb_a, mb_c)
    return [p.grad.clone() for p in learner._params], diag


@pytest.mark.parametrize("variant", [dict(), dict(share_policy=True, critic_per_agent=True, value_clip=0.2),
                                     dict(eps_correction="mixture", algo="mixgreedy"),
                                     dict(features="rich", shield=True),
                                     dict(encoder="set", critic_per_agent=True)])
@pytest.mark.parametrize("lanes", [2, 3])
def test_lanes_give_the_one_thread_gradient(variant, lanes):
    one = MAPPO(ENV, TrainConfig(**{**BASE, **variant}))
    one.collect()
    many = MAPPO(ENV, TrainConfig(**{**BASE, **variant}), lanes=lanes)
    many.load_state_dict(copy.deepcopy(one.state_dict()))
    many.ro, many.done, many.ep = one.ro, one.done, one.ep  # the same rollout
    g1, d1 = minibatch_grads(one)
    gl, dl = minibatch_grads(many)
    assert any(g.abs().max() > 0 for g in g1)
    for a, b in zip(g1, gl, strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
    for k in d1:
        torch.testing.assert_close(dl[k], d1[k], rtol=1e-4, atol=1e-6)


def test_lane_runs_are_reproducible_and_leave_one_thread_runs_alone():
    def train(lanes: int) -> list[torch.Tensor]:
        learner = MAPPO(ENV, TrainConfig(**BASE), lanes=lanes)
        for _ in range(2):
            learner.iterate()
        return [p.detach().clone() for p in learner._params]

    a, b, one = train(2), train(2), train(1)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))  # same bits from run to run
    assert not all(torch.equal(x, y) for x, y in zip(a, one, strict=True))  # another summation order
    for x, y in zip(a, one, strict=True):
        torch.testing.assert_close(x, y, rtol=1e-3, atol=1e-4)


def test_threads_pick_lanes_for_mappo_and_intra_op_threads_for_the_off_policy_learners():
    before = torch.get_num_threads()
    try:
        assert runner.set_threads(2, lanes=True) == 2 and torch.get_num_threads() == 1
        assert runner.set_threads(2, lanes=False) == 2 and torch.get_num_threads() == 2
        assert runner.set_threads(1, lanes=True) == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    assert make_learner(ENV, TrainConfig(**BASE), lanes=2, processes=False).lanes == 2
    with pytest.raises(ValueError, match="lanes must be >= 1"):
        MAPPO(ENV, TrainConfig(**BASE), lanes=0)


def test_the_flop_count_sees_the_lanes_work():
    from tirelay.train.efficiency import count_flops, update_flops

    one, two = MAPPO(ENV, TrainConfig(**BASE)), MAPPO(ENV, TrainConfig(**BASE), lanes=2)
    one.collect()
    two.collect()
    assert update_flops(two) == count_flops(one.update) and two.lanes == 2
