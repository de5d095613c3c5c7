"""Altitude and line of sight in pictures (docs/model.md §13): the Recorder reads both, the
Renderer grows a UAV's dart with its altitude and draws LoS UAV-GP links solid, NLoS
ones dashed; older recordings without these keys still render as before."""

from __future__ import annotations

import numpy as np
import pytest
from test_render import blank_frame  # tests/ is on sys.path

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import HeuristicPolicy
from tirelay.render import LINK_UG_BGR, Recorder, Renderer, uav_colour
from tirelay.render.parts import legend

SMALL = {"n_uavs": 2, "n_ground": 2, "n_nfz": 1}


def record(cfg: RelayConfig, steps: int, worlds: int = 2):
    """A heuristic rollout with the Recorder on: env, recorder, the env's altitudes after
    reset and each step, and each step's LoS flags."""
    env = RelayEnv(cfg, worlds, seed=0)
    policy = HeuristicPolicy(cfg)
    rec = Recorder(env)
    _, state = env.reset(seed=0)
    rec.capture(state)
    alts, infos = [env.uav_alt.clone()], []
    for _ in range(steps):
        result = env.step(policy(env))
        rec.capture(result)
        alts.append(env.uav_alt.clone())
        infos.append({k: v.clone() for k, v in result.info.items() if k == "los_ug"})  # info is reused
    return env, rec, alts, infos


def count_near(img: np.ndarray, r: Renderer, bgr, tol: int) -> int:
    """Pixels of the map square within `tol` of colour `bgr`."""
    L = r.L
    roi = img[L.map_y0:L.map_y0 + L.map_px, L.map_x0:L.map_x0 + L.map_px].astype(int)
    return int((np.abs(roi - np.array(bgr)).max(-1) <= tol).sum())


def test_the_recorder_reads_altitudes_and_los_flags_by_the_state_layout():
    cfg = RelayConfig(channel="a2g", altitude_mode="action", max_steps=50, **SMALL)
    env, rec, alts, infos = record(cfg, steps=8)
    a = rec.arrays()
    for k, alt in enumerate(alts):  # no episode ended: each frame is the env's state then
        np.testing.assert_allclose(a["uav_alt"][k], alt.numpy(), atol=1e-3)
    assert np.ptp(a["uav_alt"]) > 10, "the heuristic should change altitude"
    for k, info in enumerate(infos, start=1):
        np.testing.assert_array_equal(a["los_ug"][k], info["los_ug"].numpy())
    assert not a["los_ug"][0].any()  # the reset frame has no links
    # the segments after the altitudes are read from their new offsets
    np.testing.assert_array_equal(a["uav_pos"][-1], env.uav_pos.numpy())
    np.testing.assert_array_equal(a["gp_pos"][-1], env.gp_pos.numpy())
    np.testing.assert_allclose(a["battery_frac"][-1], env.battery_mah.numpy() / cfg.battery_mah, rtol=1e-6)
    assert a["t"][:, 0].tolist() == list(range(9))
    img = Renderer(rec.frames, cfg, size=240).frame(8)
    assert img.shape == (240, 480, 3)


def test_the_legend_names_what_the_config_draws():
    assert [k for k, _ in legend(RelayConfig())] == ["uav", "dead", "gp_cov", "gp", "ug", "uu", "nfz", "bat"]
    texts = [t for _, t in legend(RelayConfig(channel="a2g", altitude_mode="action", alt_min_m=60, alt_max_m=400))]
    assert "altitude 60-400 m" in texts
    assert "UAV-GP link, LoS" in texts and "UAV-GP link, NLoS" in texts and "UAV-GP link" not in texts


def altitude_frame(alt_m: float) -> dict:
    f = blank_frame()
    f["uav_pos"][0, 0] = (0.5, 0.5)
    f["uav_alt"] = np.array([[alt_m, 150.0]], np.float32)
    return f


def test_a_higher_uav_is_drawn_larger_and_fixed_altitude_ignores_the_key():
    cfg = RelayConfig(altitude_mode="action", **SMALL)
    low, high = (Renderer([altitude_frame(h)], cfg, size=720) for h in (cfg.alt_min_m, cfg.alt_max_m))
    n_low, n_high = (count_near(r.tile(0, 0), r, uav_colour(0), tol=8) for r in (low, high))
    assert n_high > 3 * n_low > 0, (n_low, n_high)  # radius x2: area x4
    fixed = RelayConfig(**SMALL)  # at fixed altitude the marker is the old one, whatever uav_alt says
    a, b = (Renderer([altitude_frame(h)], fixed, size=400).tile(0, 0) for h in (50.0, 500.0))
    np.testing.assert_array_equal(a, b)


def link_frame(los: bool) -> dict:
    f = blank_frame()
    f["uav_pos"][0, 0], f["gp_pos"][0, 0] = (0.25, 0.3), (0.75, 0.7)
    f["link_ug"][0, 0, 0], f["p_ug"][0, 0, 0] = True, 1.0
    f["los_ug"] = np.zeros((1, 2, 2), bool)
    f["los_ug"][0, 0, 0] = los
    return f


@pytest.mark.parametrize("channel", ["a2g", "fspl"])
def test_a_los_link_is_solid_and_an_nlos_link_dashed_only_with_a2g(channel):
    cfg = RelayConfig(channel=channel, **SMALL)
    drawn = []
    for los in (True, False):
        r = Renderer([link_frame(los)], cfg, size=720)  # big enough for clear gaps between dashes
        drawn.append(count_near(r.tile(0, 0), r, LINK_UG_BGR, tol=20))
    n_los, n_nlos = drawn
    if channel == "a2g":
        assert n_los > 1.3 * n_nlos > 0, (n_los, n_nlos)
    else:  # free space has no NLoS: every link stays dashed, whatever the flag
        assert n_los == n_nlos > 0


def test_a_recording_saved_before_the_altitude_and_los_keys_renders_as_before(tmp_path):
    cfg = RelayConfig(max_steps=20, **SMALL)
    _, rec, _, _ = record(cfg, steps=5)
    rec.save(tmp_path / "rec.npz")
    with np.load(tmp_path / "rec.npz") as z:  # as an older Recorder wrote it: without the two keys
        old = {k: z[k] for k in z.files if k not in ("uav_alt", "los_ug", "worlds", "config_toml")}
    now, then = Renderer(rec.arrays(), cfg, size=240), Renderer(old, cfg, size=240)
    for k in (0, 5):
        np.testing.assert_array_equal(then.frame(k), now.frame(k))
