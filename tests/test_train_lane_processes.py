"""MAPPO's lanes in processes (train/learners/lanes.py): the same bits as lanes on threads, env
slices that are the full env's worlds, checkpoints that move between the two, and clear errors
when a lane process fails."""

from __future__ import annotations

import copy

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.train.algos import make_learner
from tirelay.train.config import TrainConfig
from tirelay.train.learners.lanes import LaneError, SharedBlock
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.learners.mappo_lanes import world_slices

# terminations, dead UAVs and truncations within an iteration (as tests/test_train_lanes.py)
ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=10, nfz_mode="destroy", n_nfz=6, battery_mah=400.0)
# 32 worlds: 16 or more per lane (LANE_MIN_WORLDS), where torch's matmul rounds a lane's rows as the whole batch's
BASE = dict(worlds=32, rollout_steps=8, epochs=2, minibatches=2, hidden=16, steps=10_000, eps=0.5, seeds=2)


def same(a: torch.Tensor, b: torch.Tensor) -> bool:
    return torch.equal(a, b) or (a.shape == b.shape and bool(((a == b) | (a.isnan() & b.isnan())).all()))


def assert_same_learners(a: MAPPO, b: MAPPO) -> None:
    for p, q in zip(a._params, b._params, strict=True):
        assert torch.equal(p, q)
    sa, sb = a.opt.state_dict()["state"], b.opt.state_dict()["state"]
    for k in sa:
        for name in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(sa[k][name], sb[k][name])
    ea, eb = a.state_dict()["env"], b.state_dict()["env"]
    assert ea.keys() == eb.keys() and all(torch.equal(ea[k], eb[k]) for k in ea)


def test_an_env_slice_steps_the_full_envs_worlds():
    seeds, W, j0, j1 = [3, 8], 9, 4, 7
    full = RelayEnv(ENV, 2 * W, seed=seeds)
    part = RelayEnv(ENV, 2 * (j1 - j0), seed=seeds, first_world=j0)
    cols = [s * W + j for s in range(2) for j in range(j0, j1)]
    gen = torch.Generator().manual_seed(0)
    low, high = full.action_low, full.action_high
    ended = 0
    for _ in range(25):  # several episodes: max_steps=10, and UAVs destroyed in no-fly zones
        assert torch.equal(part.obs, full.obs[cols]) and torch.equal(part.state, full.state[cols])
        act = low + (high - low) * torch.rand(2 * W, ENV.n_uavs, ENV.act_dim, generator=gen)
        r_full, r_part = full.step(act), part.step(act[cols])
        assert torch.equal(r_part.reward, r_full.reward[cols])
        assert torch.equal(part.info["done"], full.info["done"][cols])
        ended += int(part.info["done"].sum())
    assert ended > 0
    regions = part.world_regions()
    for name, v in full.world_regions().items():
        assert torch.equal(regions[name], v[cols])
    with pytest.raises(ValueError, match="first_world"):
        RelayEnv(ENV, 2, first_world=-1)


def test_world_slices_cover_every_world_once():
    assert world_slices(7, 1) == [(0, 7)]
    assert world_slices(7, 2) == [(0, 4), (4, 7)]
    assert world_slices(7, 3) == [(0, 3), (3, 5), (5, 7)]


def test_a_shared_block_is_the_same_memory_in_two_mappings():
    specs = [("a", (3, 5), "float32"), ("b", (7,), "bool"), ("c", (2, 3), "int64")]
    one = SharedBlock(specs)
    try:
        two = SharedBlock(specs, path=one.path)
        one["a"].copy_(torch.arange(15.0).view(3, 5))
        one["c"][1, 2] = 41
        two["b"][3] = True
        assert torch.equal(two["a"], torch.arange(15.0).view(3, 5)) and int(two["c"][1, 2]) == 41
        assert bool(one["b"][3]) and int(one["b"].sum()) == 1
        assert all(t.data_ptr() % 64 == 0 for t in one.tensors.values())
    finally:
        one.unlink()


MIXTURE = dict(algo="mixgreedy", eps_correction="mixture", critic_per_agent=True)


@pytest.mark.slow
@pytest.mark.parametrize("variant, lanes", [(dict(), 2), (MIXTURE, 2), (dict(share_policy=True, value_clip=0.2), 3)])
def test_lane_processes_split_by_rows_give_the_thread_lanes_bits(variant, lanes):
    tc = TrainConfig(**{**BASE, **variant, "lane_split": "rows"})
    procs = MAPPO(ENV, tc, lanes=lanes, processes=True)
    assert procs.world_lanes == world_slices(32, lanes) and len(procs._workers.workers) == lanes - 1
    assert procs.member_ranges is None
    assert_trains_as(MAPPO(ENV, tc, lanes=lanes), procs)


def assert_trains_as(reference: MAPPO, procs: MAPPO) -> None:
    """Three iterations of both: the same metrics (episodes finished), parameters and Adam state; then
    the lane processes closed."""
    try:
        for _ in range(3):
            mr, mp = reference.iterate(), procs.iterate()
            assert mr.keys() == mp.keys() and all(same(mr[k], mp[k]) for k in mr)
        assert float(mp["episodes"].sum()) > 0
        assert_same_learners(reference, procs)
    finally:
        procs.close()


# seeds=2, 2 UAVs: 4 independent actors and 2 critics over 2 lanes; 2 shared actors (twice a critic's rows)
# and 2 critics over 3 lanes: one actor, one actor, both critics
@pytest.mark.parametrize("variant, lanes, ranges", [
    (dict(), 2, [((0, 3), (0, 0)), ((3, 4), (0, 2))]),
    (dict(algo="mixgreedy", eps_correction="mixture"), 2, [((0, 3), (0, 0)), ((3, 4), (0, 2))]),
    (dict(share_policy=True, value_clip=0.2), 3, [((0, 1), (0, 0)), ((1, 2), (0, 0)), ((2, 2), (0, 2))])])
@pytest.mark.slow
def test_lane_processes_split_by_member_give_one_threads_bits(variant, lanes, ranges):
    tc = TrainConfig(**{**BASE, **variant})
    procs = MAPPO(ENV, tc, lanes=lanes, processes=True)
    assert procs.member_ranges == ranges
    assert_trains_as(MAPPO(ENV, tc), procs)


@pytest.mark.slow
def test_members_that_do_not_split_evenly_split_rows():
    # one shared actor (3x a critic's rows: 3 UAVs) and one critic cannot be even over 2 lanes
    env = RelayConfig(n_uavs=3, n_ground=3, max_steps=10)
    uneven = MAPPO(env, TrainConfig(**{**BASE, "seeds": 1, "share_policy": True}), lanes=2, processes=True)
    per_agent = MAPPO(ENV, TrainConfig(**MIXTURE, **BASE), lanes=2, processes=True)
    try:
        assert uneven.member_ranges is None and per_agent.member_ranges is None
    finally:
        uneven.close()
        per_agent.close()


@pytest.mark.slow
@pytest.mark.parametrize("lane_split", ["rows", "members"])
def test_checkpoints_move_between_thread_and_process_lanes(lane_split):
    tc = TrainConfig(**BASE, lane_split=lane_split)
    procs = MAPPO(ENV, tc, lanes=2, processes=True)
    try:
        procs.iterate()
        # member lanes compute what one thread does, row lanes what row lanes on threads do
        threads = MAPPO(ENV, tc, lanes=2 if lane_split == "rows" else 1)
        threads.load_state_dict(copy.deepcopy(procs.state_dict()))
        again = MAPPO(ENV, tc, lanes=2, processes=True)
        try:
            again.load_state_dict(copy.deepcopy(threads.state_dict()))  # and back into lane processes
            for _ in range(2):
                m1, m2, m3 = procs.iterate(), threads.iterate(), again.iterate()
                assert all(same(m1[k], m2[k]) and same(m1[k], m3[k]) for k in m1)
            assert_same_learners(procs, threads)
            assert_same_learners(again, threads)
        finally:
            again.close()
    finally:
        procs.close()


@pytest.mark.slow
def test_a_failed_lane_process_is_a_clear_error_and_close_stops_them():
    learner = MAPPO(ENV, TrainConfig(**BASE), lanes=2, processes=True)
    worker = learner._workers.workers[0]
    try:
        learner.iterate()
        learner._workers.send(1, {"cmd": "no such command"})
        with pytest.raises(LaneError, match="(?s)update lane 1 .*failed.*unknown lane command"):
            learner._workers.receive(1)
        learner.iterate()  # the worker answered with its traceback and goes on
        worker.proc.kill()
        with pytest.raises(LaneError, match="update lane 1 .*exited with status -9"):
            learner.iterate()
    finally:
        learner.close()
    assert worker.proc.poll() is not None
    with pytest.raises(RuntimeError, match="lane processes were closed"):
        learner.iterate()
    learner.state_dict()  # its networks and state stay readable


@pytest.mark.slow
def test_close_ends_the_lane_processes_and_lanes_in_picks_them():
    learner = make_learner(ENV, TrainConfig(**BASE), lanes=2)
    assert learner.processes and learner._workers is not None
    procs = [w.proc for w in learner._workers.workers]
    learner.close()
    assert all(p.poll() is not None for p in procs)
    assert not make_learner(ENV, TrainConfig(**{**BASE, "lanes_in": "threads"}), lanes=2).processes
    assert not make_learner(ENV, TrainConfig(**BASE), lanes=1).processes
    assert not make_learner(ENV, TrainConfig(**{**BASE, "worlds": 31}), lanes=2).processes  # < 16 per lane
    with pytest.raises(ValueError, match="lanes_in must be one of"):
        TrainConfig(**{**BASE, "lanes_in": "gpus"})
    with pytest.raises(ValueError, match="3 lane processes need at least as many worlds"):
        MAPPO(ENV, TrainConfig(**{**BASE, "worlds": 2}), lanes=3, processes=True)
