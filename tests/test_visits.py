"""The visit map (`obs_visits = R`, docs/model.md §9): the kernels write it as the reference does, it is
a memory every UAV could keep from its own observations, and the rich features carry it."""

from __future__ import annotations

import pytest
import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import HeuristicPolicy, RandomPolicy
from tirelay.spec import obs_segments
from tirelay.train.networks.features import ObsFeatures

from test_kernels_match_reference import lockstep


@pytest.mark.parametrize("fields", [
    dict(obs_visits=1, explore_cells=5, max_steps=15),  # small grid: cells off the map on every side
    dict(obs_visits=3, n_uavs=1, n_nfz=0, obs_nfz=0, max_steps=12),
    dict(obs_visits=2, battery_mah=150.0, n_uavs=4, max_steps=20),  # UAVs die: their rows are zeros
    dict(obs_visits=2, channel="a2g", altitude_mode="action", interference="cochannel", n_channels=2, max_steps=20),
])
def test_kernels_write_the_visit_map_as_the_reference_does(fields):
    cfg = RelayConfig(**fields)
    assert lockstep(cfg, worlds=5, steps=35, seed=3) >= 5  # across resets, where the grid empties


def test_the_visit_map_is_what_a_uav_can_count_from_its_own_observations():
    """Every live UAV's position is in each UAV's observation (own absolute, the others relative), so
    UAV 0 can count the world's visits itself: its count equals the env's grid, and the map from it
    equals the observed one. So the visit map is a memory of the UAV's own observations."""
    cfg = RelayConfig(obs_visits=2)
    R, C, N = cfg.obs_visits, cfg.explore_cells, cfg.n_uavs
    seg = obs_segments(cfg)
    env = RelayEnv(cfg, 4, seed=9)
    policy = HeuristicPolicy(cfg)
    counts = torch.zeros(4, C, C, dtype=torch.int64)
    for t in range(60):
        env.step(policy(env))
        o = env.obs[:, 0]  # UAV 0's observation (W, obs_dim)
        own = o[:, seg["own_pos"].slice]
        pos = torch.cat([own[:, None], own[:, None] + o[:, seg["uav_rel"].slice].view(4, N - 1, 2)], 1)
        live = torch.cat([torch.ones(4, 1), o[:, seg["uav_alive"].slice]], 1) > 0.5
        cell = (pos.double() * C).floor().long().clamp(max=C - 1)
        for w in range(4):
            for k in range(N):
                if live[w, k]:
                    counts[w, cell[w, k, 0], cell[w, k, 1]] += 1
        assert bool(env.alive.all())  # (no deaths in these 60 steps: every UAV visits)
        assert torch.equal(counts, env.explore.long()), f"step {t}"
        cx, cy = cell[:, 0, 0], cell[:, 0, 1]
        pad = torch.zeros(4, C + 2 * R, C + 2 * R, dtype=torch.float64)
        pad[:, R:R + C, R:R + C] = 1.0 / torch.sqrt(counts.double() + 1.0)
        want = torch.stack([pad[w, cx[w]:cx[w] + 2 * R + 1, cy[w]:cy[w] + 2 * R + 1].reshape(-1) for w in range(4)])
        assert torch.allclose(o[:, seg["visits"].slice].double(), want, atol=1e-7)


def test_the_map_reads_what_the_next_visit_pays():
    cfg = RelayConfig(obs_visits=1, n_uavs=1, n_nfz=0)
    env = RelayEnv(cfg, 1, seed=0)
    centre = obs_segments(cfg)["visits"].start + 4  # (dx, dy) = (0, 0)
    assert float(env.obs[0, 0, centre]) == 1.0  # a fresh episode: nothing visited
    hover = torch.zeros(1, 1, 3)
    for k in range(1, 4):
        res = env.step(hover)
        assert float(env.obs[0, 0, centre]) == pytest.approx((k + 1) ** -0.5)  # count k after k visits
        assert float(res.info["r_explore"][0]) == pytest.approx(k ** -0.5)  # this visit paid 1/sqrt(k)


def test_the_default_observation_has_no_map_and_rich_features_carry_it_at_the_end_of_own():
    assert RelayConfig().obs_dim == 42 and obs_segments(RelayConfig())["visits"].count == 0
    cfg = RelayConfig(obs_visits=2)
    assert cfg.obs_dim == 42 + 25
    env = RelayEnv(cfg, 3, seed=1)
    env.step(RandomPolicy(cfg, 0)(env))
    feats = ObsFeatures("rich", cfg)
    own = feats.entities(env.obs)["own"]
    assert own.shape[-1] == feats.widths["own"] == ObsFeatures("rich", RelayConfig()).widths["own"] + 25
    assert torch.equal(own[..., -25:], env.obs[..., obs_segments(cfg)["visits"].slice])
    assert feats.flat(env.obs).shape[-1] == feats.dim


@pytest.mark.parametrize("bad", [-1, 4, 1.5, True])
def test_bad_radii_are_refused_in_one_line(bad):
    with pytest.raises(ValueError, match="obs_visits"):
        RelayConfig(obs_visits=bad)
