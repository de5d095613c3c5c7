"""The renderer and the video writers as a specification (tirelay.render, tirelay.render.video, `tirelay render`)."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tirelay.render import video
from tirelay.cli import main
from tirelay.config import RelayConfig
from tirelay.render import DEAD_BGR, LINK_UG_BGR, LINK_UU_BGR, Renderer, uav_colour
from tirelay.render.video import VideoWriterError, open_video

CFG = RelayConfig(n_uavs=2, n_ground=2, n_nfz=1)
SIZE = 400


def blank_frame(cfg: RelayConfig = CFG, t: int = 5) -> dict[str, np.ndarray]:
    """One recorded world (V = 1) as the Recorder lays it out, everything in the map's corners."""
    N, M, K, C = cfg.n_uavs, cfg.n_ground, cfg.k_max, cfg.explore_cells
    return {
        "t": np.array([t], np.int32), "uav_pos": np.array([[[0.05, 0.05], [0.95, 0.05]]], np.float32)[:, :N],
        "alive": np.ones((1, N), bool), "battery_frac": np.ones((1, N), np.float32),
        "power_dbm": np.full((1, N), 30.0, np.float32),
        "gp_pos": np.array([[[0.05, 0.95], [0.95, 0.95]]], np.float32)[:, :M], "covered": np.zeros((1, M), bool),
        "p_ug": np.zeros((1, N, M), np.float32), "p_uu": np.zeros((1, N, N), np.float32),
        "link_ug": np.zeros((1, N, M), bool), "link_uu": np.zeros((1, N, N), bool),
        "nfz": np.zeros((1, K, 3), np.float32), "nfz_count": np.zeros(1, np.int32),
        "explore": np.zeros((1, C, C), np.int32), "reward": np.zeros(1, np.float32),
        "coverage": np.zeros(1, np.float32), "connectivity": np.zeros(1, np.float32),
        "energy_mah": np.zeros(1, np.float32), "done": np.zeros(1, bool),
    }


def draw(frame, size: int = SIZE) -> tuple[np.ndarray, Renderer]:
    r = Renderer([frame], CFG, size=size)
    return r.tile(0, 0), r


def pixel_at(img, r: Renderer, x: float, y: float) -> np.ndarray:
    col, row = r.L.pixel(x, y)
    return img[row, col].astype(int)


def close_to(px: np.ndarray, bgr, tol: int = 30) -> bool:
    return bool(np.abs(px - np.array(bgr)).max() <= tol)


def read_video(path: Path) -> tuple[int, int, int, float]:
    """(decoded frames, width, height, fps) as cv2.VideoCapture sees the file."""
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"cv2 cannot open {path}"
    fps = cap.get(cv2.CAP_PROP_FPS)
    n, shape = 0, None
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n, shape = n + 1, img.shape
    cap.release()
    return n, shape[1], shape[0], fps


def some_frames(n: int = 6) -> Renderer:
    """A short hand-made recording: UAV 0 flies right, no env needed."""
    frames = []
    for k in range(n):
        f = blank_frame(t=k)
        f["uav_pos"][0, 0] = (0.2 + 0.1 * k, 0.5)
        frames.append(f)
    return Renderer(frames, CFG, size=200)


# ---------------------------------------------------------------- pictures
def test_uav_is_drawn_in_its_colour_at_its_recorded_position():
    f = blank_frame()
    f["uav_pos"][0] = [(0.3, 0.7), (0.7, 0.3)]
    img, r = draw(f)
    assert close_to(pixel_at(img, r, 0.3, 0.7), uav_colour(0), tol=3)
    assert close_to(pixel_at(img, r, 0.7, 0.3), uav_colour(1), tol=3)


def test_map_y_axis_points_up():
    r = draw(blank_frame())[1]
    (c0, top), (_, bottom) = r.L.pixel(0.0, 0.99), r.L.pixel(0.0, 0.01)
    assert top < bottom and c0 == r.L.map_x0


def test_no_fly_zone_is_red_at_its_centre_and_only_there():
    f = blank_frame()
    f["nfz"][0, 0], f["nfz_count"][0] = (0.5, 0.5, 0.1), 1
    img, r = draw(f)
    b, g, red = pixel_at(img, r, 0.5, 0.5)
    assert red > g + 40 and red > b + 40, (b, g, red)
    b, g, red = pixel_at(img, r, 0.5, 0.2)
    assert abs(red - g) < 10 and abs(red - b) < 10


def test_established_uav_gp_link_is_purple_at_its_midpoint():
    f = blank_frame()
    f["uav_pos"][0, 0], f["gp_pos"][0, 0] = (0.25, 0.3), (0.75, 0.7)
    f["link_ug"][0, 0, 0], f["p_ug"][0, 0, 0] = True, 1.0
    img, r = draw(f)
    assert close_to(pixel_at(img, r, 0.5, 0.5), LINK_UG_BGR)


def test_no_purple_where_no_link_is_established():
    f = blank_frame()
    f["uav_pos"][0, 0], f["gp_pos"][0, 0] = (0.25, 0.3), (0.75, 0.7)
    f["p_ug"][0, 0, 0] = 0.4  # a probability below the threshold: not established, not drawn
    img, r = draw(f)
    assert not close_to(pixel_at(img, r, 0.5, 0.5), LINK_UG_BGR, tol=100)


def test_link_opacity_follows_its_probability():
    f = blank_frame()
    f["uav_pos"][0, 0], f["gp_pos"][0, 0] = (0.25, 0.3), (0.75, 0.7)
    f["link_ug"][0, 0, 0] = True
    f["p_ug"][0, 0, 0] = 1.0
    full, r = draw(f)
    f["p_ug"][0, 0, 0] = 0.6
    faint, _ = draw(f)
    f["link_ug"][0, 0, 0] = False
    none, _ = draw(f)
    mid = [pixel_at(im, r, 0.5, 0.5) for im in (full, faint, none)]
    g = [px[1] for px in mid]  # purple has little green; the background is near white
    assert g[0] < g[1] < g[2]


def test_established_uav_uav_link_is_green_at_its_midpoint():
    f = blank_frame()
    f["uav_pos"][0] = [(0.2, 0.4), (0.8, 0.6)]
    f["link_uu"][0, 0, 1] = f["link_uu"][0, 1, 0] = True
    f["p_uu"][0, 0, 1] = f["p_uu"][0, 1, 0] = 1.0
    img, r = draw(f)
    assert close_to(pixel_at(img, r, 0.5, 0.5), LINK_UU_BGR)


def test_dead_uav_is_a_grey_cross():
    f = blank_frame()
    f["uav_pos"][0, 0], f["alive"][0, 0] = (0.4, 0.6), False
    img, r = draw(f)
    assert close_to(pixel_at(img, r, 0.4, 0.6), DEAD_BGR, tol=40)


def test_frame_tiles_four_worlds_in_a_two_by_two_grid():
    f = {k: np.repeat(v, 4, axis=0) for k, v in blank_frame().items()}
    r = Renderer([f], CFG, size=200)
    assert r.frame(0).shape == (400, 400, 3)


# ------------------------------------------------------------------- video
@pytest.fixture
def no_pyav(monkeypatch):
    monkeypatch.setattr(video, "pyav_h264_available", lambda: False)


def write(path: Path, renderer: Renderer, codec: str, fps: float = 10):
    h, w, _ = renderer.frame_shape
    with open_video(path, fps, w, h, codec) as v:
        for k in range(renderer.T):
            v.write(renderer.frame(k))
    return v


def test_h264_writer_makes_a_browser_mp4(tmp_path):
    av = pytest.importorskip("av", reason="PyAV is not installed (pip install av) - the H.264 writer is untested")
    r = some_frames()
    v = write(tmp_path / "a.mp4", r, "h264")
    assert "H.264" in v.description
    assert read_video(tmp_path / "a.mp4") == (r.T, 200, 200, 10.0)
    with av.open(str(tmp_path / "a.mp4")) as c:
        s = c.streams.video[0]
        assert (s.codec_context.name, s.codec_context.pix_fmt) == ("h264", "yuv420p")


def test_auto_falls_back_to_opencv_mp4v_without_pyav(tmp_path, no_pyav):
    r = some_frames()
    v = write(tmp_path / "b.mp4", r, "auto", fps=12)
    assert "mp4v" in v.description
    assert read_video(tmp_path / "b.mp4") == (r.T, 200, 200, 12.0)


def test_forced_mp4v_writer_is_used_even_with_pyav(tmp_path):
    r = some_frames()
    assert "OpenCV mp4v" in write(tmp_path / "c.mp4", r, "mp4v").description
    assert read_video(tmp_path / "c.mp4")[0] == r.T


def test_h264_without_pyav_says_what_to_install(tmp_path, no_pyav):
    with pytest.raises(VideoWriterError, match="pip install av"):
        open_video(tmp_path / "d.mp4", 10, 64, 64, "h264")


def test_render_command_asks_for_pyav_before_simulating_when_h264_is_forced(tmp_path, no_pyav, capsys):
    assert main(["render", "--codec", "h264", "--out", str(tmp_path / "h.mp4")]) == 2
    captured = capsys.readouterr()
    assert "pip install av" in captured.err and "recorded" not in captured.out


def test_odd_frame_sides_are_padded_to_even(tmp_path):
    with open_video(tmp_path / "e.mp4", 10, 121, 81, "auto") as v:
        for _ in range(3):
            v.write(np.full((81, 121, 3), 200, np.uint8))
    assert read_video(tmp_path / "e.mp4")[1:3] == (122, 82)


def test_failed_write_leaves_neither_file_nor_temp(tmp_path):
    out = tmp_path / "f.mp4"
    out.write_bytes(b"old")
    with pytest.raises(ValueError, match="uint8 BGR"):
        with open_video(out, 10, 64, 64, "mp4v") as v:
            v.write(np.zeros((32, 32, 3), np.uint8))
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.mp4"]


# --------------------------------------------------------------------- CLI
def test_render_command_writes_video_and_snapshot_strip(tmp_path, capsys):
    out, snap = tmp_path / "r.mp4", tmp_path / "s.png"
    rc = main(["render", "--policy", "heuristic", "--worlds", "2", "--steps", "12", "--size", "200",
               "--fps", "10", "--out", str(out), "--snapshot", str(snap), "--snapshot-steps", "0,6,12"])
    assert rc == 0
    assert read_video(out) == (13, 400, 200, 10.0)
    img = cv2.imread(str(snap))
    assert img.shape == (200, 3 * 400 + 2 * 8, 3)
    assert "writer:" in capsys.readouterr().out


def test_bench_render_reports_frames_per_second(capsys):
    assert main(["bench", "render", "--frames", "4", "--size", "200"]) == 0
    assert "draw + encode" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--size", "301"], "--size must be an even"),
    (["--worlds", "0"], "--worlds must be in"),
    (["--snapshot", "x.png", "--snapshot-steps", "0,500"], "--snapshot-steps must be frame indices"),
    (["--out", "x.avi"], "--out must name a .mp4"),
])
def test_bad_render_arguments_are_reported(argv, message, capsys):
    assert main(["render", *argv]) == 2
    assert message in capsys.readouterr().err


def test_a_missing_checkpoint_is_one_line(tmp_path, capsys):
    assert main(["render", "--checkpoint", str(tmp_path / "p.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"tirelay render: error: checkpoint not found: {tmp_path / 'p.pt'}"


def test_checkpoint_policy_runs_on_its_own_config(tmp_path, monkeypatch):
    import types

    from tirelay.policies import make_policy

    trained = RelayConfig(n_uavs=2, n_ground=3)
    seen = {}

    def load_policy(path):
        hover = make_policy("hover", trained)
        seen["path"] = path

        def policy(env):
            seen["n_uavs"] = env.config.n_uavs
            return hover(env)

        return policy, trained

    monkeypatch.setitem(sys.modules, "tirelay.train.checkpoint", types.SimpleNamespace(load_policy=load_policy))
    snap, ck = tmp_path / "c.png", tmp_path / "ck.pt"
    ck.write_bytes(b"")  # the path is checked before torch loads; the loader above reads nothing
    rc = main(["render", "--checkpoint", str(ck), "--worlds", "1", "--steps", "3", "--size", "200",
               "--snapshot", str(snap), "--set", "max_steps=50"])
    assert rc == 0 and snap.exists()
    assert seen == {"path": str(ck), "n_uavs": 2}


def test_config_file_does_not_combine_with_checkpoint(capsys):
    assert main(["render", "--checkpoint", "x.pt", "--config", "c.toml"]) == 2
    assert "--config does not combine with --checkpoint" in capsys.readouterr().err


def test_missing_checkpoint_is_reported(tmp_path, capsys):
    assert main(["render", "--checkpoint", str(tmp_path / "nowhere.pt")]) == 2
    assert "checkpoint" in capsys.readouterr().err
