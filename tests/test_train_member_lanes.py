"""MAPPO's lanes split by member (train/learners/member_lanes.py): which members each lane takes,
member networks that are views of the population's, one lane's gradients, clip and Adam step equal
to the whole population's on one thread, and the config field. (Whole runs in lane processes against
one thread, and their checkpoints: tests/test_train_lane_processes.py.)"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.learners.member_lanes import MemberLane, lane_slices, member_batch, member_split, member_view
from tirelay.train.learners.ppo_data import Batch

ENV = RelayConfig(n_uavs=3, n_ground=3, max_steps=10, nfz_mode="destroy", n_nfz=6, battery_mah=400.0)
BASE = dict(worlds=16, rollout_steps=8, epochs=2, minibatches=2, hidden=16, steps=10_000, eps=0.5)


@pytest.mark.parametrize("fields, lanes, ranges", [
    # 3 actors and a critic of about the same size: two actors | one actor and the critic
    (dict(seeds=1), 2, [((0, 2), (0, 0)), ((2, 3), (0, 1))]),
    (dict(seeds=2), 2, [((0, 4), (0, 0)), ((4, 6), (0, 2))]),
    (dict(seeds=3), 3, [((0, 4), (0, 0)), ((4, 8), (0, 0)), ((8, 9), (0, 3))]),
    (dict(seeds=1), 3, None),  # 4 members of one size cannot be even over 3 lanes
    # a shared actor has 3x a critic's rows (3 UAVs): 3 to 1 cannot be even over 2 lanes; 3+3 to 3+1+1+1 can
    (dict(seeds=1, share_policy=True), 2, None),
    (dict(seeds=3, share_policy=True), 2, [((0, 2), (0, 0)), ((2, 3), (0, 3))]),
    (dict(seeds=1, critic_per_agent=True), 2, None),  # several critics per replica: rows
    (dict(seeds=1, encoder="set"), 2, None),  # not PopMLP actors and critics: rows
    (dict(seeds=1, rollout_steps=2, minibatches=4), 2, None),  # 8 rows a minibatch: MKL may round them otherwise
])
def test_members_split_where_the_lanes_work_is_even(fields, lanes, ranges):
    learner = MAPPO(ENV, TrainConfig(**{**BASE, **fields}))
    assert member_split(learner, lanes) == ranges
    assert member_split(learner, 1) is None


def test_a_member_view_shares_the_populations_parameters():
    learner = MAPPO(ENV, TrainConfig(**BASE, seeds=2))
    sub = member_view(learner.actor, 2, 5)
    assert sub.pop == sub.mlp.pop == 3
    for p_sub, p in zip(sub.parameters(), learner.actor.parameters()):
        assert p_sub.data_ptr() == p[2:5].data_ptr() and p_sub.shape == p[2:5].shape
    before = learner.actor.log_std.detach().clone()
    with torch.no_grad():
        sub.log_std.add_(1.0)  # a step of the view is a step of the population's members 2-4, of no other
    after = learner.actor.log_std.detach()
    assert torch.equal(after[2:5], before[2:5] + 1.0) and torch.equal(after[2:5], sub.log_std)
    assert torch.equal(after[:2], before[:2]) and torch.equal(after[5:], before[5:])
    obs = torch.randn(learner.actor.pop, 64, learner.env.obs_dim)
    with torch.no_grad():
        assert torch.equal(sub.mean(obs[2:5]), learner.actor.mean(obs)[2:5])
    assert member_view(learner.critic, 1, 1) is None


def _batch_and_rows(learner: MAPPO) -> tuple[Batch, torch.Tensor, torch.Tensor, torch.Tensor]:
    learner.collect()
    with torch.no_grad():
        b = learner._training_batch()
    perm_c, perm_a = learner._permutations(b.obs.shape[1], b.state.shape[1])
    m = perm_c.shape[1] // 2
    return b, perm_a[:, :m], perm_c[:, :m], learner._alive_counts(b, [perm_a[:, :m]])[0]


def test_a_lanes_gradients_are_the_populations_on_its_members():
    learner = MAPPO(ENV, TrainConfig(**BASE, seeds=2))
    b, mb_a, mb_c, cnt = _batch_and_rows(learner)
    loss, diag = learner._loss(b, mb_a, mb_c, cnt, mb_c.shape[1], True)
    full = torch.autograd.grad(loss, learner._params)
    n_actor = len(list(learner.actor.parameters()))
    for (a0, a1), (c0, c1) in member_split(learner, 2):
        lane = MemberLane(learner, (a0, a1), (c0, c1), moments=[])  # its networks only: no step
        mine = member_batch(b, (a0, a1), (c0, c1))
        sub_loss, sub_diag = learner._loss(mine, mb_a[a0:a1], mb_c[c0:c1], cnt[a0:a1], mb_c.shape[1], True,
                                           actor=lane.actor, critic=lane.critic)
        grads = torch.autograd.grad(sub_loss, lane.params)
        want = [g[a0:a1] for g in full[:n_actor]] * (a1 > a0) + [g[c0:c1] for g in full[n_actor:]] * (c1 > c0)
        assert len(grads) == len(want) and all(torch.equal(g, w) for g, w in zip(grads, want))
        for name, v in sub_diag.items():
            lo, hi = (c0, c1) if name == "value_loss" else (a0, a1)
            assert torch.equal(v, diag[name][lo:hi]), name


# 2 UAVs x 2 seeds: a lane of one actor of four (how torch sums a column depends on the columns)
@pytest.mark.parametrize("n_uavs, seeds", [(3, 2), (3, 1), (2, 2)])
def test_a_lanes_clip_and_adam_steps_are_flat_adams_on_its_members(n_uavs, seeds):
    env = RelayConfig(n_uavs=n_uavs, n_ground=3, max_steps=10)
    tc = TrainConfig(**BASE, seeds=seeds, lr=3e-4, critic_lr=1e-3)
    whole, split = MAPPO(env, tc), MAPPO(env, tc)
    split.opt.init_state()
    moments = [(st["exp_avg"], st["exp_avg_sq"]) for st in (split.opt.state[p] for p in split._params)]
    lanes = [MemberLane(split, *ranges, moments=lane_slices(split, *ranges, moments))
             for ranges in member_split(split, 2)]
    gen = torch.Generator().manual_seed(1)
    clipped = 0
    for step in range(30):
        # gradients from 1e-6 to 10: some members clipped (max_grad_norm 0.5), some not
        grads = [torch.randn(p.shape, generator=gen) * 10.0 ** float(torch.randint(-6, 2, (1,), generator=gen))
                 for p in whole._params]
        for p, g in zip(whole._params, grads):
            p.grad = g.clone()
        norms = [whole.opt.clip_group(0, 0.5), whole.opt.clip_group(1, 0.5)]
        clipped += int(sum((n > 0.5).sum() for n in norms))
        whole.opt.step()
        for lane in lanes:
            (a0, a1), (c0, c1) = lane.actors, lane.critics
            n_actor = len(lane.groups[0])
            mine = ([g[a0:a1].clone() for g in grads[:len(list(split.actor.parameters()))]] * (a1 > a0)
                    + [g[c0:c1].clone() for g in grads[len(list(split.actor.parameters())):]] * (c1 > c0))
            got = lane._clip(mine, 0.5)
            if n_actor:
                assert torch.equal(got[0], norms[0][a0:a1])
            if c1 > c0:
                assert torch.equal(got[1], norms[1][c0:c1])
            lane.steps = np.float32(step)
            lane._step(mine, (tc.lr, tc.critic_lr))
        for p, q in zip(whole._params, split._params):
            assert torch.equal(p, q)
    assert 0 < clipped < 30 * 8  # some members clipped, some not
    state = whole.opt.state_dict()["state"]
    for k, (m, v) in enumerate(moments):
        assert torch.equal(state[k]["exp_avg"], m) and torch.equal(state[k]["exp_avg_sq"], v)


def test_lane_split_is_a_config_field_and_old_runs_split_rows():
    assert TrainConfig().lane_split == "members"
    saved = TrainConfig().to_dict()
    del saved["lane_split"]  # a run saved before the field: row lanes, as it was trained
    assert TrainConfig.from_saved(saved).lane_split == "rows"
    with pytest.raises(ValueError, match="lane_split must be one of"):
        TrainConfig(lane_split="columns")
    assert MAPPO(ENV, TrainConfig(**BASE), lanes=2).member_ranges is None  # thread lanes always split rows
