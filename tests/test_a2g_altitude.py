"""docs/model.md §13 as a specification: the air-to-ground LoS channel and altitude as an action.

The NumPy reference is the model; the kernels are held to it in test_kernels_match_reference.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch
from reference_helpers import place, still_world

from tirelay import rng
from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.reference import ReferenceEnv
from tirelay.reference_parts import fspl_db, link_prob
from tirelay.spec import obs_segments, state_segments

# Al-Hourani, Kandeepan and Lardner (2014) as docs/model.md §13 tabulates it: a, b, eta_LoS, eta_NLoS.
PAPER = {"suburban": (4.88, 0.43, 0.1, 21.0), "urban": (9.61, 0.16, 1.0, 20.0),
         "dense_urban": (12.08, 0.11, 1.6, 23.0), "highrise": (27.23, 0.08, 2.3, 34.0)}



def actions(cfg: RelayConfig, power_dbm: float = 30.0, a_z: float | None = None) -> torch.Tensor:
    a = torch.zeros(1, cfg.n_uavs, cfg.act_dim)
    a[..., 2] = power_dbm
    if a_z is not None:
        a[..., 3] = a_z
    return a


# ------------------------------------------------------------------ config


def test_presets_fill_the_channel_fields_with_the_papers_values():
    for name, (a, b, eta_los, eta_nlos) in PAPER.items():
        got = RelayConfig(channel="a2g", environment=name).a2g
        assert (got["los_a"], got["los_b"], got["eta_los_db"], got["eta_nlos_db"]) == (a, b, eta_los, eta_nlos)
        assert (got["sigma_los_db"], got["sigma_nlos_db"]) == (2.0, 6.0)


def test_a_field_set_by_hand_wins_over_the_preset_and_survives_toml(tmp_path):
    cfg = RelayConfig(channel="a2g", environment="highrise", eta_nlos_db=30)
    assert cfg.a2g["eta_nlos_db"] == 30.0 and cfg.a2g["los_a"] == 27.23
    cfg.to_toml(tmp_path / "c.toml")
    back = RelayConfig.from_toml(tmp_path / "c.toml")
    assert back == cfg and back.los_a is None
    assert RelayConfig().with_overrides(["channel=a2g", "environment=suburban", "los_b=0.5"]).a2g["los_b"] == 0.5


@pytest.mark.parametrize("change, words", [
    ({"channel": "los"}, "channel must be one of"),
    ({"environment": "urbn"}, "environment must be one of"),
    ({"altitude_mode": "free"}, "altitude_mode must be one of"),
    ({"los_a": -1.0}, "los_a must be > 0"),
    ({"alt_min_m": 600.0}, "alt_min_m < alt_max_m"),
    ({"altitude_mode": "action", "uav_altitude_m": 40.0}, "must lie in [alt_min_m, alt_max_m]"),
    ({"climb_max_m": 0.0}, "climb_max_m must be > 0"),
])
def test_bad_channel_and_altitude_settings_are_refused_with_the_field_named(change, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        RelayConfig(**change)


def test_altitude_control_adds_a_z_to_the_action_box_and_altitudes_to_obs_and_state():
    fixed, free = RelayConfig(), RelayConfig(altitude_mode="action")
    assert (fixed.act_dim, free.act_dim) == (3, 4)
    assert free.action_low[3] == -1.0 and free.action_high[3] == 1.0
    n = free.n_uavs
    assert free.obs_dim == fixed.obs_dim + n and free.state_dim == fixed.state_dim + n
    seg = obs_segments(free)
    assert seg["own_alt"].start == seg["own_power"].stop and seg["uav_rel_alt"].start == seg["uav_rel"].stop
    assert state_segments(free)["uav_alt"].start == state_segments(free)["uav_pos"].stop
    assert obs_segments(fixed)["own_alt"].size == 0


# ------------------------------------------------------------------ channel


@pytest.mark.parametrize("environment", list(PAPER))
@pytest.mark.parametrize("theta_deg", [5.0, 20.0, 45.0, 80.0])
def test_p_los_is_al_hourani_at_the_links_elevation(environment, theta_deg):
    cfg = RelayConfig(channel="a2g", environment=environment, n_uavs=1, n_ground=1, n_nfz=0)
    h_map = cfg.uav_altitude_m / math.tan(math.radians(theta_deg)) / cfg.area_m
    env = still_world(cfg, [[0.5, 0.5]], [[0.5 + h_map, 0.5]])
    info = env.step(actions(cfg)).info
    d_h = cfg.area_m * abs(float(env._gp_pos[0, 0, 0]) - float(env._uav_pos[0, 0, 0]))  # as stored (float32)
    theta = math.degrees(math.atan2(cfg.uav_altitude_m, d_h))
    a, b = PAPER[environment][:2]
    assert float(info["p_los"][0]) == pytest.approx(1.0 / (1.0 + a * math.exp(-b * (theta - a))), rel=1e-6)


@pytest.mark.slow
def test_los_is_drawn_per_link_at_its_probability():
    cfg = RelayConfig(channel="a2g", environment="urban", n_nfz=0)
    env = RelayEnv(cfg, 2048, seed=4)
    hits, want = 0.0, 0.0
    for _ in range(5):
        info = env.step(torch.tensor([0.0, 0.0, 30.0]).expand(2048, 3, 3).contiguous()).info
        hits += float(info["los_ug"].float().mean())
        want += float(info["p_los"].mean())
    # 5 x 2048 x 15 links: the frequency is within ~4 standard errors of the mean probability
    assert hits / 5 == pytest.approx(want / 5, abs=4 * math.sqrt(0.25 / (5 * 2048 * 15)))


def test_a_los_link_has_the_los_loss_and_no_fading_a_nlos_link_the_nlos_loss_and_fading():
    cfg = RelayConfig(channel="a2g", environment="suburban", n_uavs=1, n_ground=2, n_nfz=0)
    env = still_world(cfg, [[0.5, 0.5]], [[0.51, 0.5], [0.8, 0.5]], seed=9)
    info = env.step(actions(cfg, 30.0)).info
    key = rng.world_key(9, 0, 0, 1)
    for j in range(2):
        z = rng.normal(rng.draw_bits(key, rng.S_SHADOW_AG, j))[0]
        fade = -10 * math.log10(rng.exp1(rng.draw_bits(key, rng.S_FADE_AG, j))[0])
        h = cfg.area_m * abs(float(env._gp_pos[0, j, 0]) - float(env._uav_pos[0, 0, 0]))
        d = math.sqrt(h * h + cfg.uav_altitude_m ** 2)
        los = bool(info["los_ug"][0, 0, j])
        a, b, eta_los, eta_nlos = PAPER["suburban"]
        p_los = 1 / (1 + a * math.exp(-b * (math.degrees(math.atan2(cfg.uav_altitude_m, h)) - a)))
        assert los == (rng.uniform(rng.draw_bits(key, rng.S_LOS_AG, j))[0] < p_los)
        loss = fspl_db(np.float64(d), 2.4) + (eta_los + 2.0 * z if los else eta_nlos + 6.0 * z + fade)
        assert float(info["p_ug"][0, 0, j]) == pytest.approx(float(link_prob(30.0 + 3.0 - loss, -75.0, 4.0)), rel=1e-5)
    assert info["los_ug"][0, 0].tolist() == [True, False]  # near: high elevation; far: low (this draw)


def test_the_free_space_channel_counts_every_live_link_as_line_of_sight():
    cfg = RelayConfig(n_nfz=0)
    info = ReferenceEnv(cfg, 2, seed=1).step(torch.tensor([0.0, 0.0, 30.0]).expand(2, 3, 3)).info
    assert torch.all(info["los_ug"]) and torch.all(info["p_los"] == 1.0)


# ----------------------------------------------------------------- altitude


def test_climbing_stops_at_alt_max_and_descending_at_alt_min():
    cfg = RelayConfig(altitude_mode="action", n_nfz=0, alt_min_m=60.0, alt_max_m=200.0, uav_altitude_m=150.0)
    env = ReferenceEnv(cfg, 1, seed=2)
    seen = []
    for a_z in [1.0] * 3 + [-3.0] * 8:  # -3 is clipped to -1
        env.step(actions(cfg, 20.0, a_z))
        seen.append(float(env.uav_alt[0, 0]))
    assert seen[:3] == [180.0, 200.0, 200.0]
    assert seen[3:6] == [170.0, 140.0, 110.0] and seen[-1] == 60.0 and min(seen) == 60.0


def test_climbing_costs_k_climb_per_metre_and_descending_costs_nothing_extra():
    cfg = RelayConfig(altitude_mode="action", n_uavs=1, n_nfz=0)
    env = ReferenceEnv(cfg, 1, seed=3)
    base = cfg.e_hover_mah + cfg.k_comm_mah_per_w * 10 ** (20.0 / 10) / 1000
    spent = []
    for a_z in (0.5, -1.0, 0.0):
        before = float(env.battery_mah[0, 0])
        env.step(actions(cfg, 20.0, a_z))
        spent.append(before - float(env.battery_mah[0, 0]))
    assert spent[0] == pytest.approx(base + cfg.k_climb_mah_per_m * 15.0, abs=1e-3)
    assert spent[1] == pytest.approx(base, abs=1e-3) and spent[2] == pytest.approx(base, abs=1e-3)


def test_links_use_each_uavs_altitude_and_uav_pairs_their_3d_distance():
    cfg = RelayConfig(altitude_mode="action", n_uavs=2, n_ground=1, n_nfz=0, uav_altitude_m=200.0)
    env = still_world(cfg, [[0.5, 0.5], [0.5, 0.5]], [[0.5, 0.5]])
    a = actions(cfg, 30.0)
    a[0, 0, 3], a[0, 1, 3] = 1.0, -1.0  # 230 m and 170 m: 60 m apart, though above one another
    env.step(a)
    alt = env.uav_alt[0].tolist()
    assert alt == [230.0, 170.0]
    # r_uav: -1 for a pair closer than d_safe_uu = 200 m in 3-D
    assert float(env.step(actions(cfg, 30.0, 0.0)).info["r_uav"][0]) == -1.0
    a[0, 0, 3], a[0, 1, 3] = 1.0, -1.0
    for _ in range(3):
        info = env.step(a).info  # 320 m and 80 m: 240 m apart
    assert float(info["p_uu"][0, 0, 1]) > 0.0
    assert float(info["r_uav"][0]) == pytest.approx(float(info["p_uu"][0, 0, 1]), abs=1e-7)
    # the GP straight below each UAV is as far as that UAV's own altitude
    key = rng.world_key(0, 0, 0, int(env.t[0]))
    for i, d_m in enumerate(env.uav_alt[0].tolist()):
        x, f = (rng.draw_bits(key, s, i) for s in (rng.S_SHADOW_AG, rng.S_FADE_AG))
        loss = fspl_db(np.float64(d_m), 2.4) + 6.0 * rng.normal(x)[0] - 10 * math.log10(rng.exp1(f)[0])
        assert float(info["p_ug"][0, i, 0]) == pytest.approx(float(link_prob(33.0 - loss, -75.0, 4.0)), rel=1e-5)


def test_observation_and_state_hold_normalised_altitudes():
    cfg = RelayConfig(altitude_mode="action", n_uavs=3, alt_min_m=50.0, alt_max_m=450.0, uav_altitude_m=250.0)
    env = ReferenceEnv(cfg, 1, seed=6)
    a = actions(cfg, 30.0)
    a[0, :, 3] = torch.tensor([1.0, 0.0, -1.0])
    obs, state = env.step(a)[:2]
    seg, sseg = obs_segments(cfg), state_segments(cfg)
    assert obs[0, 0, seg["own_alt"].slice].tolist() == pytest.approx([230.0 / 400.0])
    assert obs[0, 0, seg["uav_rel_alt"].slice].tolist() == pytest.approx([-30.0 / 400.0, -60.0 / 400.0])
    assert state[0, sseg["uav_alt"].slice].tolist() == pytest.approx([230.0 / 400, 200.0 / 400, 170.0 / 400])


def test_a_blocked_move_keeps_its_altitude_too():
    cfg = RelayConfig(altitude_mode="action", nfz_mode="block", n_uavs=1, n_ground=1)
    env = ReferenceEnv(cfg, 1, seed=1)
    place(env, 0, uav_xy=[[0.30, 0.5]], zones=[[0.40, 0.5, 0.05]])
    a = actions(cfg, 20.0, 1.0)
    a[0, 0, 0] = 0.1  # 0.05 map units east: into the zone
    env.step(a)
    assert float(env.uav_pos[0, 0, 0]) == pytest.approx(0.30) and float(env.uav_alt[0, 0]) == cfg.uav_altitude_m


def test_a_3_wide_action_on_an_altitude_controlled_env_is_refused_with_the_reason():
    env = RelayEnv(RelayConfig(altitude_mode="action"), 2, seed=0)
    with pytest.raises(ValueError, match="altitude_mode='action' adds a_z"):
        env.step(torch.zeros(2, 3, 3))


def test_episode_metrics_report_the_chosen_altitude_and_p_los():
    cfg = RelayConfig(altitude_mode="action", channel="a2g", max_steps=6, n_nfz=0)
    env = ReferenceEnv(cfg, 2, seed=8)
    alts, p_los = [], []
    for t in range(6):
        info = env.step(actions(cfg, 30.0, 1.0).expand(2, -1, -1)).info
        alts.append(info["altitude_m"].clone())
        p_los.append(info["p_los"].clone())
    assert alts[0].tolist() == [180.0, 180.0] and alts[-1].tolist() == [330.0, 330.0]
    assert torch.all(info["done"])
    assert info["episode_altitude_m"].tolist() == pytest.approx(torch.stack(alts).mean(0).tolist())
    assert info["episode_p_los"].tolist() == pytest.approx(torch.stack(p_los).mean(0).tolist(), rel=1e-6)
    assert torch.all(p_los[-1] > p_los[0])  # higher: steeper elevations, more line of sight
