"""docs/model.md §14 as a specification: co-channel interference (SINR) on every link.

The reference is checked against hand computations; the kernels are held to the reference
in lockstep (whole episodes, resets, dead UAVs, every channel and altitude combination).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from reference_helpers import still_world
from test_kernels_match_reference import lockstep

from tirelay import rng
from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.reference import ReferenceEnv
from tirelay.reference_parts import fspl_db, link_probs_ug, link_probs_uu, uav_distances_m
from tirelay.spec import obs_segments, state_segments
from tirelay.types import INFO_DOC

NOISE_MW = 10.0 ** (-94.0 / 10.0)


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))



def hover(cfg: RelayConfig, powers) -> torch.Tensor:
    a = torch.zeros(1, cfg.n_uavs, cfg.act_dim)
    a[0, :, 2] = torch.tensor(powers, dtype=torch.float32)
    return a


# ------------------------------------------------------------------ kernels = reference


def test_one_shared_channel_matches_for_a_whole_episode_and_across_the_reset():
    assert lockstep(RelayConfig(interference="cochannel", max_steps=40), worlds=5, steps=50) == 5


def test_a_channel_per_uav_matches():
    lockstep(RelayConfig(interference="cochannel", n_channels=3, max_steps=30), worlds=4, steps=40, seed=2)


def test_two_channels_shared_by_five_uavs_match():
    lockstep(RelayConfig(interference="cochannel", n_uavs=5, n_channels=2, max_steps=30), worlds=4, steps=40,
             seed=5)


def test_dead_uavs_stop_interfering_and_match():
    # small batteries (a 50 dBm step alone costs 100 mAh) and large destroying zones: UAVs die at
    # different steps, while the others fly on
    cfg = RelayConfig(interference="cochannel", n_uavs=4, battery_mah=300.0, nfz_mode="destroy", n_nfz=6,
                      nfz_r_min=0.1, nfz_r_max=0.2, max_steps=40)
    assert lockstep(cfg, worlds=6, steps=45, seed=7) > 6


def test_a_single_uav_matches():
    lockstep(RelayConfig(interference="cochannel", n_uavs=1, max_steps=25), worlds=3, steps=30, seed=1)


@pytest.mark.parametrize("changes", [
    {"channel": "a2g"},
    {"altitude_mode": "action"},
    {"channel": "a2g", "altitude_mode": "action", "n_channels": 2, "n_uavs": 4},
], ids=["a2g", "altitude", "a2g-altitude-2ch"])
def test_with_the_air_to_ground_channel_and_altitude_matches(changes):
    lockstep(RelayConfig(interference="cochannel", max_steps=30, **changes), worlds=4, steps=35, seed=3)


@pytest.mark.slow
def test_sixteen_uavs_on_three_channels_with_everything_on_match():
    cfg = RelayConfig(interference="cochannel", n_uavs=16, n_ground=20, n_channels=3, nfz_mode="destroy",
                      n_nfz=(0, 6), channel="a2g", altitude_mode="action", battery_mah=800.0, max_steps=40)
    lockstep(cfg, worlds=6, steps=60, seed=9)


# ------------------------------------------------------------------ the formulas


def hand_rssi_ug(cfg, key, uav_xy, gp_xy, power):
    """(N, M) RSSI under channel='fspl', written out from the documented draws."""
    n, m = len(uav_xy), len(gp_xy)
    out = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            item = i * m + j
            z = rng.normal(rng.draw_bits(key, rng.S_SHADOW_AG, item))[0]
            fade = -10 * math.log10(rng.exp1(rng.draw_bits(key, rng.S_FADE_AG, item))[0])
            h = cfg.area_m * math.sqrt((gp_xy[j, 0] - uav_xy[i, 0]) ** 2 + (gp_xy[j, 1] - uav_xy[i, 1]) ** 2)
            d = max(math.sqrt(h * h + cfg.uav_altitude_m ** 2), 1.0)
            out[i, j] = power[i] + cfg.g_ant_db - (fspl_db(np.float64(d), cfg.freq_ghz) + cfg.sigma_ag_db * z + fade)
    return out


def hand_rssi_uu(cfg, key, uav_xy, power):
    """(N, N) directed RSSI, transmitter first (diagonal unused)."""
    n = len(uav_xy)
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            item = i * n + j
            z = rng.normal(rng.draw_bits(key, rng.S_SHADOW_AA, item))[0]
            fade = -10 * math.log10(rng.exp1(rng.draw_bits(key, rng.S_FADE_AA, item))[0])
            d = max(cfg.area_m * math.sqrt((uav_xy[j, 0] - uav_xy[i, 0]) ** 2 + (uav_xy[j, 1] - uav_xy[i, 1]) ** 2), 1.0)
            out[i, j] = power[i] + cfg.g_ant_db - (fspl_db(np.float64(d), cfg.freq_ghz) + cfg.sigma_aa_db * z + fade)
    return out


def test_a_channel_per_uav_leaves_noise_alone_the_interference_free_probability_times_the_snr_factor():
    gen = np.random.default_rng(0)
    n, m = 4, 6
    none = RelayConfig(n_uavs=n, n_ground=m)
    alone = none.replace(interference="cochannel", n_channels=n)
    for trial in range(5):
        key = rng.world_key(trial, 0, 0, 1)
        uav_xy, gp_xy = gen.uniform(0.3, 0.7, (n, 2)), gen.uniform(0.2, 0.8, (m, 2))
        power = gen.uniform(0.0, 50.0, n)
        active = np.ones(n, dtype=bool)
        rssi = hand_rssi_ug(none, key, uav_xy, gp_xy, power)
        snr = rssi + 94.0  # SINR with no interferer: the signal over the noise floor alone
        free = link_probs_ug(none, key, uav_xy, np.full(n, 150.0), power, active, gp_xy)
        got = link_probs_ug(alone, key, uav_xy, np.full(n, 150.0), power, active, gp_xy)
        want = np.vectorize(lambda r, s: sigmoid((r + 75.0) / 4.0) * sigmoid(s / 2.0))(rssi, snr)
        np.testing.assert_allclose(got.p, want, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(got.p, free.p * np.vectorize(lambda s: sigmoid(s / 2.0))(snr), rtol=1e-12,
                                   atol=1e-300)
        np.testing.assert_allclose(got.sinr_db, snr, rtol=0, atol=1e-9)

        d_uu = uav_distances_m(none, uav_xy, np.full(n, 150.0))
        rssi_uu = hand_rssi_uu(none, key, uav_xy, power)
        directed = np.vectorize(lambda r: sigmoid((r + 75.0) / 4.0) * sigmoid((r + 94.0) / 2.0))(rssi_uu)
        want_uu = np.where(np.eye(n, dtype=bool), 0.0, np.minimum(directed, directed.T))
        np.testing.assert_allclose(link_probs_uu(alone, key, d_uu, power, active).p, want_uu, rtol=1e-12, atol=1e-300)


def test_the_sinr_matches_a_hand_computation_on_a_hand_built_geometry():
    # three UAVs around one GP; with two channels UAVs 0 and 2 share channel 0, UAV 1 is alone
    uav_xy = np.array([[0.50, 0.52], [0.53, 0.50], [0.47, 0.47]], np.float32)
    gp_xy = np.array([[0.5, 0.5]], np.float32)
    power = [20.0, 35.0, 10.0]
    for n_channels, interferers in [(1, {0: [1, 2], 1: [0, 2], 2: [0, 1]}), (2, {0: [2], 1: [], 2: [0]})]:
        cfg = RelayConfig(interference="cochannel", n_channels=n_channels, n_uavs=3, n_ground=1, n_nfz=0)
        env = still_world(cfg, uav_xy, gp_xy, seed=11)
        info = env.step(hover(cfg, power)).info
        key = rng.world_key(11, 0, 0, 1)
        xy = uav_xy.astype(np.float64)
        rssi = hand_rssi_ug(cfg, key, xy, gp_xy.astype(np.float64), power)[:, 0]
        received = 10.0 ** (rssi / 10.0)
        sinrs, limited = [], 0
        for u in range(3):
            sinr = 10 * math.log10(received[u] / (NOISE_MW + sum(received[v] for v in interferers[u])))
            sensitivity, factor = sigmoid((rssi[u] + 75.0) / 4.0), sigmoid(sinr / 2.0)
            assert float(info["p_ug"][0, u, 0]) == pytest.approx(sensitivity * factor, rel=1e-5, abs=1e-30)
            sinrs.append(sinr)
            limited += factor < sensitivity
        assert float(info["sinr_db"][0]) == pytest.approx(sum(sinrs) / 3, rel=1e-5)
        assert float(info["interference_limited"][0]) == pytest.approx(limited / 3)

        # UAV-UAV: the direction u -> v hears every live w not in {u, v} on u's channel, at v
        rssi_uu = hand_rssi_uu(cfg, key, xy, power)
        rx = 10.0 ** (rssi_uu / 10.0)

        def directed(u, v):
            noise_and_i = NOISE_MW + sum(rx[w, v] for w in interferers[u] if w != v)
            return sigmoid((rssi_uu[u, v] + 75.0) / 4.0) * sigmoid(10 * math.log10(rx[u, v] / noise_and_i) / 2.0)

        for u, v in [(0, 1), (0, 2), (1, 2)]:
            want = min(directed(u, v), directed(v, u))  # the weaker direction counts
            assert float(info["p_uu"][0, u, v]) == pytest.approx(want, rel=1e-5, abs=1e-30)


def test_each_links_flag_says_whether_its_sinr_factor_is_below_its_sensitivity_factor():
    # the geometry above on one channel; a pair takes the flag of its weaker direction
    uav_xy = np.array([[0.50, 0.52], [0.53, 0.50], [0.47, 0.47]], np.float32)
    power = [20.0, 35.0, 10.0]
    cfg = RelayConfig(interference="cochannel", n_uavs=3, n_ground=1, n_nfz=0)
    info = still_world(cfg, uav_xy, np.array([[0.5, 0.5]], np.float32), seed=11).step(hover(cfg, power)).info
    key, xy = rng.world_key(11, 0, 0, 1), uav_xy.astype(np.float64)
    rssi = hand_rssi_ug(cfg, key, xy, np.array([[0.5, 0.5]]), power)[:, 0]
    rx = 10.0 ** (rssi / 10.0)
    for u in range(3):
        sinr = 10 * math.log10(rx[u] / (NOISE_MW + sum(rx[v] for v in range(3) if v != u)))
        assert bool(info["limited_ug"][0, u, 0]) == (sigmoid(sinr / 2.0) < sigmoid((rssi[u] + 75.0) / 4.0))
    assert float(info["interference_limited"][0]) == pytest.approx(float(info["limited_ug"][0].float().mean()))
    rssi_uu = hand_rssi_uu(cfg, key, xy, power)
    rx_uu = 10.0 ** (rssi_uu / 10.0)

    def direction(u, v):  # (probability, limited) of u -> v
        sinr = 10 * math.log10(rx_uu[u, v] / (NOISE_MW + sum(rx_uu[w, v] for w in range(3) if w not in (u, v))))
        sensitivity, factor = sigmoid((rssi_uu[u, v] + 75.0) / 4.0), sigmoid(sinr / 2.0)
        return sensitivity * factor, factor < sensitivity

    seen = set()
    for u, v in [(0, 1), (0, 2), (1, 2)]:
        (p_uv, lim_uv), (p_vu, lim_vu) = direction(u, v), direction(v, u)
        want = lim_uv if p_uv <= p_vu else lim_vu
        assert bool(info["limited_uu"][0, u, v]) == bool(info["limited_uu"][0, v, u]) == want
        seen |= {lim_uv, lim_vu}
    assert seen == {True, False}  # both kinds of direction occur here
    assert not info["limited_uu"][0].diagonal().any()


def test_more_power_covers_your_gp_and_drowns_your_neighbours():
    uav_xy = np.array([[0.50, 0.52], [0.55, 0.50]], np.float32)
    gp_xy = np.array([[0.5, 0.5], [0.56, 0.5]], np.float32)
    cfg = RelayConfig(interference="cochannel", n_uavs=2, n_ground=2, n_nfz=0)
    p = {}
    for loud in (10.0, 40.0):
        env = still_world(cfg, uav_xy, gp_xy, seed=3)
        p[loud] = env.step(hover(cfg, [loud, 25.0])).info["p_ug"][0]
    assert p[40.0][0, 0] > p[10.0][0, 0]  # UAV 0's own GP link gains
    assert p[40.0][1, 1] < p[10.0][1, 1]  # UAV 1's link to its GP loses


def test_interference_off_reports_zero_sinr_and_no_limited_links():
    env = RelayEnv(RelayConfig(), 2, seed=0)
    info = env.step(torch.tensor([0.0, 0.0, 30.0]).expand(2, 3, 3).contiguous()).info
    assert info["sinr_db"].tolist() == [0.0, 0.0] and info["interference_limited"].tolist() == [0.0, 0.0]
    assert not info["limited_ug"].any() and not info["limited_uu"].any()


# ------------------------------------------------------------------ layout and info


def test_the_channel_segments_sit_where_the_model_puts_them():
    cfg = RelayConfig(interference="cochannel")
    obs, state = obs_segments(cfg), state_segments(cfg)
    assert obs["own_channel"].start == obs["own_power"].stop and obs["time"].start == obs["own_channel"].stop
    assert obs["uav_power"].start == obs["uav_alive"].stop
    assert obs["uav_same_channel"].start == obs["uav_power"].stop and obs["nfz"].start == obs["uav_same_channel"].stop
    assert obs["own_channel"].size == 1 and obs["uav_power"].size == obs["uav_same_channel"].size == 2
    assert list(state)[-2:] == ["uav_power", "uav_channel"]
    assert state["uav_power"].start == state["time"].stop and state["uav_channel"].stop == cfg.state_dim
    assert obs["nfz"].stop == cfg.obs_dim == RelayConfig().obs_dim + 5
    assert cfg.state_dim == RelayConfig().state_dim + 6
    with_alt = obs_segments(cfg.replace(altitude_mode="action"))
    assert with_alt["own_channel"].start == with_alt["own_alt"].stop == with_alt["own_power"].stop + 1
    for seg in ("own_channel", "uav_power", "uav_same_channel"):
        assert obs_segments(RelayConfig())[seg].size == 0
    for seg in ("uav_power", "uav_channel"):
        assert state_segments(RelayConfig())[seg].size == 0


def test_the_observation_and_state_hold_powers_and_channels():
    cfg = RelayConfig(interference="cochannel", n_uavs=4, n_channels=3, n_nfz=0)
    env = RelayEnv(cfg, 1, seed=0)
    powers = [0.0, 10.0, 25.0, 50.0]
    a = torch.zeros(1, 4, 3)
    a[0, :, 2] = torch.tensor(powers)
    res = env.step(a)
    obs, state, seg, sseg = res.obs[0], res.state[0], obs_segments(cfg), state_segments(cfg)
    frac = [p / 50.0 for p in powers]
    for i in range(4):
        others = [k for k in range(4) if k != i]
        assert obs[i, seg["own_channel"].slice].tolist() == pytest.approx([(i % 3) / 3])
        assert obs[i, seg["uav_power"].slice].tolist() == pytest.approx([frac[k] for k in others])
        assert obs[i, seg["uav_same_channel"].slice].tolist() == [float(k % 3 == i % 3) for k in others]
    assert state[sseg["uav_power"].slice].tolist() == pytest.approx(frac)
    assert state[sseg["uav_channel"].slice].tolist() == pytest.approx([0.0, 1 / 3, 2 / 3, 0.0])


def test_both_envs_report_the_sinr_keys():
    cfg = RelayConfig(interference="cochannel")
    assert {"sinr_db", "interference_limited"} <= set(INFO_DOC)
    for env in (RelayEnv(cfg, 2, seed=0), ReferenceEnv(cfg, 2, seed=0)):
        env.reset(seed=0)
        info = env.step(torch.tensor([0.0, 0.0, 30.0]).expand(2, 3, 3).contiguous()).info
        assert info["sinr_db"].dtype == torch.float32 and info["sinr_db"].shape == (2,)
        assert torch.isfinite(info["sinr_db"]).all() and (info["sinr_db"] != 0).all()
        assert ((info["interference_limited"] >= 0) & (info["interference_limited"] <= 1)).all()


# ------------------------------------------------------------------ config


@pytest.mark.parametrize("changes, message", [
    ({"interference": "shared"}, "interference must be one of ('none', 'cochannel'), got 'shared'"),
    ({"n_channels": 0}, "n_channels must be >= 1, got 0"),
    ({"n_channels": 1.5}, "n_channels must be an integer, got 1.5"),
    ({"sinr_scale_db": 0.0}, "sinr_scale_db must be > 0, got 0.0"),
])
def test_bad_interference_settings_are_rejected_with_the_value_seen(changes, message):
    with pytest.raises(ValueError) as e:
        RelayConfig(**changes)
    assert str(e.value) == message


def test_interference_is_off_by_default_and_set_from_the_command_line():
    cfg = RelayConfig()
    assert (cfg.interference, cfg.n_channels, cfg.noise_dbm, cfg.sinr_th_db, cfg.sinr_scale_db) == (
        "none", 1, -94.0, 0.0, 2.0)
    on = cfg.with_overrides(["interference=cochannel", "n_channels=4"])
    assert on.cochannel and on.n_channels == 4


def test_the_docs_layout_tables_with_interference_are_the_specs():
    from pathlib import Path

    from tirelay.spec import layout_table

    notes = (Path(__file__).resolve().parents[1] / "docs" / "model-notes.md").read_text()
    cfg = RelayConfig(interference="cochannel")
    assert layout_table(obs_segments(cfg)) in notes and layout_table(state_segments(cfg)) in notes
