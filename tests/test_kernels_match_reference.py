"""The Taichi kernels compute what the NumPy reference computes, value by value, step by step."""

from __future__ import annotations

import random

import pytest
import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.reference import ReferenceEnv
from tirelay.types import FINAL_KEYS

STATE_VIEWS = ("uav_pos", "uav_alt", "battery_mah", "alive", "power_dbm", "gp_pos", "gp_vel", "gp_speed",
               "nfz", "nfz_count", "explore", "t", "episode")


def assert_same(name, got, want, rows=None):
    if rows is not None:
        got, want = got[rows], want[rows]
    assert got.shape == want.shape and got.dtype == want.dtype, (name, got.shape, want.shape, got.dtype, want.dtype)
    if got.dtype.is_floating_point:
        torch.testing.assert_close(got, want, rtol=1e-5, atol=2e-5, msg=lambda m: f"{name}: {m}")
    else:
        assert torch.equal(got, want), f"{name} differs at {(got != want).nonzero()[:5].tolist()}"


def random_actions(gen, W, N, cfg):
    """Actions a bit beyond the box, so clipping is exercised too."""
    a = torch.rand((W, N, cfg.act_dim), generator=gen)
    m = cfg.move_max * 1.3
    lo, hi = cfg.power_min_dbm - 5, cfg.power_max_dbm + 5
    parts = [a[..., 0] * 2 * m - m, a[..., 1] * 2 * m - m, lo + a[..., 2] * (hi - lo)]
    if cfg.altitude_control:
        parts.append(a[..., 3] * 2.6 - 1.3)  # a_z beyond [-1, 1] too
    return torch.stack(parts, dim=2)


def lockstep(cfg: RelayConfig, worlds: int, steps: int, seed: int = 0, action_seed: int = 1):
    """Step both envs on the same actions and compare every output; returns finished-episode count."""
    fast, ref = RelayEnv(cfg, worlds, seed=seed), ReferenceEnv(cfg, worlds, seed=seed)
    fo, fs = fast.reset(seed=seed)
    ro, rs = ref.reset(seed=seed)
    assert_same("reset obs", fo, ro)
    assert_same("reset state", fs, rs)
    gen = torch.Generator().manual_seed(action_seed)
    finished = 0
    for t in range(steps):
        a = random_actions(gen, worlds, cfg.n_uavs, cfg)
        f, r = fast.step(a), ref.step(a)
        where = f"step {t}"
        for field in ("obs", "state", "reward", "terminated", "truncated"):
            assert_same(f"{where} {field}", getattr(f, field), getattr(r, field))
        assert set(f.info) == set(r.info)
        done = r.info["done"]
        assert_same(f"{where} done", f.info["done"], done)
        for key in f.info:
            assert_same(f"{where} info[{key}]", f.info[key], r.info[key], rows=done if key in FINAL_KEYS else None)
        for view in STATE_VIEWS:
            assert_same(f"{where} {view}", getattr(fast, view), getattr(ref, view))
        finished += int(done.sum())
    return finished


def test_default_config_matches_for_a_whole_episode_and_across_the_reset():
    cfg = RelayConfig(max_steps=60)
    assert lockstep(cfg, worlds=6, steps=75) == 6


@pytest.mark.parametrize("mode", ["penalty", "block", "destroy"])
def test_each_nfz_mode_matches(mode):
    # big zones, many of them, so UAVs meet them often
    cfg = RelayConfig(nfz_mode=mode, n_nfz=8, nfz_r_min=0.1, nfz_r_max=0.25, max_steps=40)
    lockstep(cfg, worlds=6, steps=50, seed=3)


def test_single_uav_single_gp_no_zones_matches():
    lockstep(RelayConfig(n_uavs=1, n_ground=1, n_nfz=0, max_steps=30), worlds=4, steps=45)


def test_mixed_per_world_nfz_counts_match():
    cfg = RelayConfig(n_nfz=(0, 9), max_steps=25)
    fast = RelayEnv(cfg, 16, seed=5)
    assert len(set(fast.nfz_count.tolist())) > 2
    lockstep(cfg, worlds=8, steps=60, seed=5)


def test_batteries_running_out_mid_episode_match():
    # ~14-30 mAh per step against a 300 mAh battery: UAVs die around step 10-20
    cfg = RelayConfig(battery_mah=300.0, max_steps=100, nfz_mode="destroy", n_nfz=4)
    assert lockstep(cfg, worlds=6, steps=60, seed=7) >= 6


@pytest.mark.parametrize("environment, nfz_mode", [("suburban", "penalty"), ("urban", "block"),
                                                   ("dense_urban", "destroy"), ("highrise", "penalty")])
@pytest.mark.slow
@pytest.mark.parametrize("altitude_mode", ["fixed", "action"])
def test_each_a2g_preset_and_altitude_mode_matches_for_whole_episodes(environment, nfz_mode, altitude_mode):
    # docs/model.md §13; big zones so block and destroy act, a low ceiling so climbs hit the bounds
    cfg = RelayConfig(channel="a2g", environment=environment, altitude_mode=altitude_mode, nfz_mode=nfz_mode,
                      n_nfz=6, nfz_r_min=0.08, nfz_r_max=0.2, alt_max_m=260.0, max_steps=25)
    assert lockstep(cfg, worlds=5, steps=55, seed=21) >= 10


def test_altitude_control_on_the_free_space_channel_matches():
    cfg = RelayConfig(altitude_mode="action", climb_max_m=80.0, alt_min_m=10.0, n_uavs=4, max_steps=30)
    lockstep(cfg, worlds=5, steps=40, seed=22)


@pytest.mark.parametrize("case", range(6))
def test_random_configs_match(case):
    r = random.Random(1000 + case)
    lo = r.randint(0, 4)
    cfg = RelayConfig(
        n_uavs=r.randint(1, 6), n_ground=r.randint(1, 9), n_nfz=(lo, lo + r.randint(0, 4)),
        nfz_mode=r.choice(["penalty", "block", "destroy"]), max_steps=r.randint(5, 30),
        explore_cells=r.randint(1, 12), obs_nfz=r.randint(0, 5), battery_mah=r.uniform(100, 4000),
        gp_max_speed=r.uniform(0, 0.05), gp_turn_prob=r.uniform(0, 1), uav_speed_scale=r.uniform(0.1, 2.0),
        sigma_ag_db=r.uniform(0, 10), rssi_th_dbm=r.uniform(-90, -60), power_min_dbm=r.uniform(-10, 10),
        nfz_r_min=0.03, nfz_r_max=r.uniform(0.03, 0.3), w_explore=r.uniform(0, 2), w_uav=r.uniform(0, 2),
        channel=r.choice(["fspl", "a2g"]), environment=r.choice(["suburban", "urban", "dense_urban", "highrise"]),
        altitude_mode=r.choice(["fixed", "action"]), los_b=r.uniform(0.05, 0.5), eta_nlos_db=r.uniform(10, 40),
        alt_min_m=r.uniform(0, 100), alt_max_m=r.uniform(160, 800), climb_max_m=r.uniform(5, 100),
        k_climb_mah_per_m=r.uniform(0, 0.1),
    )
    lockstep(cfg, worlds=5, steps=40, seed=case, action_seed=case)


def test_world_trajectory_does_not_depend_on_batch_size():
    cfg = RelayConfig(max_steps=30)
    small, big = RelayEnv(cfg, 3, seed=11), RelayEnv(cfg, 4096, seed=11)
    gen = torch.Generator().manual_seed(0)
    for _ in range(40):
        a = random_actions(gen, 4096, cfg.n_uavs, cfg)
        rs, rb = small.step(a[:3].clone()), big.step(a)
        assert torch.equal(rs.obs, rb.obs[:3])
        assert torch.equal(rs.reward, rb.reward[:3])
        assert torch.equal(small.uav_pos, big.uav_pos[:3])


def test_same_seed_same_results_and_other_seed_other_results():
    cfg = RelayConfig()
    a = torch.zeros(8, 3, 3)
    a[..., 2] = 30.0
    runs = [RelayEnv(cfg, 8, seed=s) for s in (4, 4, 5)]
    out = [[env.step(a).reward.clone() for _ in range(5)] for env in runs]
    assert all(torch.equal(x, y) for x, y in zip(out[0], out[1]))
    assert not torch.equal(out[0][0], out[2][0])
    assert not torch.equal(runs[0].gp_pos, runs[2].gp_pos)


def test_replica_block_of_a_population_equals_its_solo_run():
    cfg = RelayConfig(max_steps=20)
    pop, solo = RelayEnv(cfg, 3 * 4, seed=[7, 8, 9]), RelayEnv(cfg, 4, seed=8)
    ref = ReferenceEnv(cfg, 3 * 4, seed=[7, 8, 9])
    gen = torch.Generator().manual_seed(2)
    for _ in range(25):
        a = random_actions(gen, 12, cfg.n_uavs, cfg)
        rp, rs, rr = pop.step(a), solo.step(a[4:8].clone()), ref.step(a)
        assert torch.equal(rp.obs[4:8], rs.obs)
        assert torch.equal(rp.reward[4:8], rs.reward)
        assert_same("population obs", rp.obs, rr.obs)
    assert not torch.equal(pop.gp_pos[0:4], pop.gp_pos[4:8])
