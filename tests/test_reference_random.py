"""The NumPy reference's randomness: seeds reproduce, worlds do not depend on the batch."""

from __future__ import annotations

import torch

from tirelay.config import RelayConfig
from tirelay.reference import ReferenceEnv
from tirelay.types import INFO_DOC

from reference_helpers import random_actions  # noqa: E402  (tests/ is on sys.path)


# --------------------------------------------------------- randomness, batching


def rollout(env: ReferenceEnv, steps: int, seed: int = 0) -> list:
    gen = torch.Generator().manual_seed(seed)
    return [env.step(random_actions(env, gen)) for _ in range(steps)]


def test_same_seed_same_results_different_seed_different():
    cfg = RelayConfig()
    a = rollout(ReferenceEnv(cfg, 2, seed=11), 10)
    b = rollout(ReferenceEnv(cfg, 2, seed=11), 10)
    c = rollout(ReferenceEnv(cfg, 2, seed=12), 10)
    assert all(torch.equal(x.obs, y.obs) and torch.equal(x.reward, y.reward) for x, y in zip(a, b))
    assert not torch.equal(a[0].obs, c[0].obs)


def test_world_trajectory_does_not_depend_on_batch_size():
    cfg = RelayConfig(max_steps=20)  # crosses two autoresets
    one, five = ReferenceEnv(cfg, 1, seed=7), ReferenceEnv(cfg, 5, seed=7)
    gen = torch.Generator().manual_seed(1)
    for _ in range(50):
        a = random_actions(five, gen)
        x, y = one.step(a[:1]), five.step(a)
        assert torch.equal(x.obs[0], y.obs[0]) and torch.equal(x.state[0], y.state[0])
        assert torch.equal(x.reward[0], y.reward[0])
        for key in INFO_DOC:
            assert torch.equal(x.info[key][0], y.info[key][0]), key
    assert one.episode[0] == 2


def test_smallest_world_runs():
    cfg = RelayConfig(n_uavs=1, n_ground=1, n_nfz=0, obs_nfz=0, max_steps=10)
    env = ReferenceEnv(cfg, 2)
    for out in rollout(env, 12):
        assert torch.all(out.info["connectivity"] == 0) and torch.all(out.info["r_uav"] == 0)
        assert torch.isfinite(out.obs).all() and torch.isfinite(out.reward).all()
    assert out.obs.shape == (2, 1, 5 + 3) and out.state.shape == (2, cfg.state_dim)


def test_nfz_count_varies_per_world_within_its_range():
    cfg = RelayConfig(n_nfz=(0, 5))
    env = ReferenceEnv(cfg, 32, seed=3)
    counts = env.nfz_count
    assert counts.min() >= 0 and counts.max() <= 5 and len(set(counts.tolist())) >= 3
    absent = torch.arange(5)[None, :] >= counts[:, None]
    assert torch.all(env.nfz[absent] == 0) and torch.all(env.nfz[~absent][:, 2] >= cfg.nfz_r_min)
    present_flags = env.reset(seed=3)[1][:, -6:-1]
    assert torch.equal(present_flags.bool(), ~absent)
    rollout(env, 3)
