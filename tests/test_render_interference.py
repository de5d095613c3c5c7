"""Interference in pictures (docs/model.md §14): the envs flag each link its co-channel
neighbours limit, the Recorder keeps the flags and the Renderer draws those links orange;
recordings without the flags render as before."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_render import blank_frame, close_to, pixel_at  # tests/ is on sys.path

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.render import LINK_LIMITED_BGR, LINK_UG_BGR, LINK_UU_BGR, Recorder, Renderer
from tirelay.render.parts import legend

CFG = RelayConfig(n_uavs=2, n_ground=2, n_nfz=1, interference="cochannel")


def ug_frame(limited: bool) -> dict:
    f = blank_frame()
    f["uav_pos"][0, 0], f["gp_pos"][0, 0] = (0.25, 0.3), (0.75, 0.7)
    f["link_ug"][0, 0, 0], f["p_ug"][0, 0, 0] = True, 1.0
    f["limited_ug"] = np.zeros((1, 2, 2), bool)
    f["limited_ug"][0, 0, 0] = limited
    return f


def tile(frame: dict, cfg: RelayConfig = CFG) -> tuple[np.ndarray, Renderer]:
    r = Renderer([frame], cfg, size=400)
    return r.tile(0, 0), r


def test_an_interference_limited_uav_gp_link_is_orange_and_an_unlimited_one_purple():
    img, r = tile(ug_frame(limited=True))
    assert close_to(pixel_at(img, r, 0.5, 0.5), LINK_LIMITED_BGR)
    img, r = tile(ug_frame(limited=False))
    assert close_to(pixel_at(img, r, 0.5, 0.5), LINK_UG_BGR)


def test_an_interference_limited_uav_uav_pair_is_orange():
    f = blank_frame()
    f["uav_pos"][0] = [(0.2, 0.4), (0.8, 0.6)]
    f["link_uu"][0, 0, 1] = f["link_uu"][0, 1, 0] = True
    f["p_uu"][0, 0, 1] = f["p_uu"][0, 1, 0] = 1.0
    f["limited_uu"] = np.zeros((1, 2, 2), bool)
    img, r = tile(f)
    assert close_to(pixel_at(img, r, 0.5, 0.5), LINK_UU_BGR)
    f["limited_uu"][0, 0, 1] = f["limited_uu"][0, 1, 0] = True
    img, r = tile(f)
    assert close_to(pixel_at(img, r, 0.5, 0.5), LINK_LIMITED_BGR)


def test_a_recording_without_the_flags_draws_no_link_orange():
    f = ug_frame(limited=True)
    del f["limited_ug"]
    img, r = tile(f)
    assert close_to(pixel_at(img, r, 0.5, 0.5), LINK_UG_BGR)


def test_the_legend_names_sinr_limited_links_only_with_interference():
    assert ("limited", "link, SINR-limited") in legend(CFG)
    assert "limited" not in [k for k, _ in legend(CFG.replace(interference="none"))]


@pytest.mark.parametrize("n_channels", [1, 2])
def test_the_recorder_keeps_the_envs_per_link_flags_and_the_frame_shows_them(n_channels):
    # UAV 0 400 m from GP 0, its co-channel neighbours 1.2 km either side: a link that holds
    # with a little less margin than it would alone; the other GPs far off in the corners
    cfg = RelayConfig(n_uavs=3, n_ground=4, n_nfz=0, interference="cochannel", n_channels=n_channels,
                      gp_max_speed=0.0)
    env = RelayEnv(cfg, 2, seed=0)
    rec = Recorder(env)
    _, state = env.reset(seed=0)
    env.uav_pos.copy_(torch.tensor([[0.5, 0.5], [0.62, 0.5], [0.38, 0.5]]).expand(2, -1, -1))
    env.gp_pos.copy_(torch.tensor([[0.5, 0.46], [0.02, 0.02], [0.98, 0.02], [0.98, 0.98]]).expand(2, -1, -1))
    rec.capture(env.state)
    actions = torch.zeros(2, 3, 3)
    actions[..., 2] = 45.0
    flags = []
    for _ in range(3):
        result = env.step(actions)
        rec.capture(result)
        flags.append((result.info["limited_ug"].clone(), result.info["limited_uu"].clone()))
    a = rec.arrays()
    assert not a["limited_ug"][0].any() and not a["limited_uu"][0].any()  # the reset frame has no links
    for k, (ug, uu) in enumerate(flags, start=1):
        np.testing.assert_array_equal(a["limited_ug"][k], ug.numpy())
        np.testing.assert_array_equal(a["limited_uu"][k], uu.numpy())
    drawn = a["limited_ug"] & a["link_ug"]
    if n_channels == 1:
        assert drawn.any(), "co-channel neighbours 1.2 km away must limit some established link"
        # the most opaque one (a link's opacity is its probability)
        k, v, i, j = max(np.argwhere(drawn), key=lambda kvij: a["p_ug"][tuple(kvij)])
        assert a["p_ug"][k, v, i, j] > 0.9
        r = Renderer(rec.frames, cfg, size=720)
        mid = (a["uav_pos"][k, v, i] + a["gp_pos"][k, v, j]) / 2
        img = r.tile(k, v)
        col, row = r.L.pixel(*mid)
        window = img[row - 1:row + 2, col - 1:col + 2].reshape(-1, 3).astype(int)
        assert any(close_to(px, LINK_LIMITED_BGR, tol=40) for px in window)
    else:  # UAVs 0 and 2 share channel 0; UAV 1's links hear no one and are never limited
        assert not a["limited_ug"][:, :, 1].any()
