"""The renderer's commands: `render` (rollout -> MP4 / PNG) and `bench render`."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from tirelay.cli.options import (add_planner_args, check_checkpoint_path, check_override_names, count, finish_command,
                                 holding_run_folders, load_config, policy_kwargs, write_json)
from tirelay.types import ALL_POLICIES

DEFAULT_OUT = "media/rollout.mp4"
MAX_WORLDS = 16

RENDER_EPILOG = """\
examples:
  tirelay render --policy heuristic --worlds 4 --steps 200 --out media/rollout.mp4
  tirelay render --policy random --worlds 1 --snapshot media/random.png --snapshot-steps 0,100,200
  tirelay render --checkpoint runs/mappo/checkpoint.pt --set n_nfz=5 --size 480   # or the run folder

Frame k shows the worlds after k steps (frame 0: after reset), so a run of S steps has
S + 1 frames. Each world is one square tile of --size pixels (header, map, legend); the
tiles form a grid (4 worlds -> 2x2, 6 -> 2x3), so 4 worlds at --size 720 make 1440x1440
frames. The map is the unit square with y up (image rows are flipped): map point (x, y)
is drawn x to the right, y upwards. With PyAV installed (pip install av, or the
tirelay[video] extra) the video is H.264 (yuv420p), which browsers play; without it
OpenCV's MPEG-4 Part 2 (mp4v), which desktop players play. Files appear atomically.
"""


def register(sub, bench_sub) -> None:
    from tirelay.render.video import CODECS

    p = sub.add_parser("render", help="draw a rollout of a policy to an MP4 video and/or a PNG snapshot",
                       description="Run a policy on a batch of worlds with the Recorder on and draw them, "
                                   "top-down, one tile per world: explore grid, no-fly zones, GPs, UAVs, "
                                   "links, trails, batteries, powers and the step's metrics.",
                       epilog=RENDER_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", metavar="PATH",
                     help="a trained policy (tirelay.train.checkpoint); runs on the config it was trained on, "
                          "changed only by --set")
    src.add_argument("--policy", choices=ALL_POLICIES, help="a built-in policy (default: heuristic)")
    p.add_argument("--worlds", type=count, default=4, help=f"worlds to simulate and draw, 1..{MAX_WORLDS} (default 4)")
    p.add_argument("--steps", type=count, default=200, help="steps to run (default 200 = one episode)")
    p.add_argument("--out", metavar="FILE.mp4",
                   help=f"video to write (default {DEFAULT_OUT}; none when only --snapshot is given)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of the video (default 20)")
    p.add_argument("--size", type=count, default=720,
                   help="side of ONE world's square tile in pixels, even (default 720); the frame is "
                        "rows*size x cols*size")
    p.add_argument("--snapshot", metavar="FILE.png", help="also write a PNG of one frame, or of a strip of frames")
    p.add_argument("--snapshot-steps", metavar="K,K,...",
                   help="frames of the snapshot, side by side, e.g. 0,50,199 (negative: from the end; "
                        "default: the last frame)")
    p.add_argument("--trail", type=count, default=40, help="steps of motion the trails show (default 40; 0: none)")
    p.add_argument("--codec", choices=CODECS, default="auto",
                   help="auto: H.264 if PyAV is installed, else mp4v; h264: fail without PyAV; mp4v: OpenCV")
    add_planner_args(p)
    finish_command(p, cmd_render, seed="seed of the worlds and of the policy", json=False, check=_check_args)

    b = bench_sub.add_parser("render", help="frames/s of the renderer, drawing only and drawing + encoding",
                             description="Records one heuristic rollout, then measures frames per second "
                                         "of drawing its frames, and of drawing and encoding them with each "
                                         "available writer (PyAV H.264, OpenCV mp4v).")
    b.add_argument("--frames", type=count, default=400, help="frames measured per stage (default 400 = 2 episodes)")
    b.add_argument("--size", type=count, default=720, help="tile side in pixels (default 720)")
    b.add_argument("--worlds", type=count, default=1, help="worlds per frame (default 1)")
    finish_command(b, cmd_bench_render)


# ------------------------------------------------------------------ helpers
def _load_source(args):
    """(policy, config, description) from --checkpoint or --policy, --config and --set."""
    if args.checkpoint:
        if args.config:
            raise ValueError("--config does not combine with --checkpoint (the policy runs on the config it "
                             "was trained on); change fields with --set")
        from tirelay.train.checkpoint import load_policy

        policy, config = load_policy(args.checkpoint)
        return policy, config.with_overrides(args.overrides), f"checkpoint {args.checkpoint}"
    from tirelay.policies import make_policy

    name = args.policy or "heuristic"
    config = load_config(args)
    return make_policy(name, config, seed=args.seed, **policy_kwargs(args, name)), config, f"policy {name}"


def record(config, policy, worlds: int, steps: int, seed: int, progress: bool = True):
    """Run `policy` on `worlds` worlds for `steps` steps; the Recorder's arrays (steps + 1 frames)."""
    from tirelay.env import RelayEnv
    from tirelay.render.recorder import Recorder

    env = RelayEnv(config, worlds, seed=seed)
    rec = Recorder(env, list(range(worlds)))
    _, state = env.reset(seed=seed)
    rec.capture(state)
    it = range(steps)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="simulate", unit="step", leave=False)
    for _ in it:
        rec.capture(env.step(policy(env)))
    return rec.arrays()


def _parse_steps(text: str | None, n_frames: int) -> list[int]:
    if not text:
        return [n_frames - 1]
    try:
        ks = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--snapshot-steps expects comma-separated integers, got {text!r}") from None
    bad = [k for k in ks if not -n_frames <= k < n_frames]
    if bad or not ks:
        raise ValueError(f"--snapshot-steps must be frame indices in [0, {n_frames - 1}] (or negative from "
                         f"the end), got {text!r}")
    return [k % n_frames for k in ks]


def _check_args(args) -> None:
    """What `render` can refuse before torch and Taichi load: the flags, the checkpoint path, the config."""
    if not 1 <= args.worlds <= MAX_WORLDS:
        raise ValueError(f"--worlds must be in [1, {MAX_WORLDS}] (tiles get unreadable beyond), got {args.worlds}")
    if args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    if not args.fps > 0:
        raise ValueError(f"--fps must be > 0, got {args.fps}")
    if args.size % 2 or not 120 <= args.size <= 4096:
        raise ValueError(f"--size must be an even number of pixels in [120, 4096] (H.264 needs even sides), "
                         f"got {args.size}")
    if args.trail < 0:
        raise ValueError(f"--trail must be >= 0, got {args.trail}")
    for flag, path, ext in (("--out", args.out, ".mp4"), ("--snapshot", args.snapshot, ".png")):
        if path and Path(path).suffix.lower() != ext:
            raise ValueError(f"{flag} must name a {ext} file, got {path}")
    if args.snapshot:
        _parse_steps(args.snapshot_steps, args.steps + 1)
    if args.checkpoint:
        if args.config:
            raise ValueError("--config does not combine with --checkpoint (the policy runs on the config it "
                             "was trained on); change fields with --set")
        check_checkpoint_path(args.checkpoint)
        check_override_names(args.overrides)
    else:
        load_config(args)


def write_video(renderer, path: str, fps: float, codec: str = "auto", progress: bool = True):
    """Encode every frame of `renderer` to `path`; returns the VideoWriter (closed)."""
    from tirelay.render.video import open_video

    h, w, _ = renderer.frame_shape
    frames = range(renderer.T)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc="render", unit="frame", leave=False)
    buf = None
    with open_video(path, fps, w, h, codec) as video:
        for k in frames:
            buf = renderer.frame(k, out=buf)
            video.write(buf)
    return video


# ----------------------------------------------------------------- commands
def cmd_render(args) -> int:
    _check_args(args)
    out = args.out or (None if args.snapshot else DEFAULT_OUT)
    with holding_run_folders([out, args.snapshot], "tirelay render"):
        return _render(args, out)


def _render(args, out: str | None) -> int:
    from tirelay.render import Renderer
    from tirelay.render.video import VideoWriterError, check_codec, write_png

    snap_steps = _parse_steps(args.snapshot_steps, args.steps + 1) if args.snapshot else []
    try:
        if out:
            check_codec(args.codec)  # before the rollout, not after
        policy, config, source = _load_source(args)
        arrays = record(config, policy, args.worlds, args.steps, args.seed)
        renderer = Renderer(arrays, config, size=args.size, trail_steps=args.trail)
        print(f"recorded {renderer.T} frames of {args.worlds} world(s) ({source}, seed {args.seed}); "
              f"tiles {renderer.rows}x{renderer.cols} of {args.size} px")
        if out:
            video = write_video(renderer, out, args.fps, args.codec)
    except VideoWriterError as e:  # not a ValueError: cli.main would not print it
        print(f"tirelay render: error: {e}", file=sys.stderr)
        return 2
    h, w, _ = renderer.frame_shape
    if out:
        size_mb = Path(out).stat().st_size / 1e6
        print(f"wrote {out}: {w}x{h}, {video.frames} frames at {args.fps:g} fps ({video.frames / args.fps:.1f} s), "
              f"{size_mb:.1f} MB; writer: {video.description}")
    if args.snapshot:
        img = renderer.strip(snap_steps)
        write_png(args.snapshot, img)
        print(f"wrote {args.snapshot}: {img.shape[1]}x{img.shape[0]}, frame(s) {', '.join(map(str, snap_steps))}")
    return 0


def cmd_bench_render(args) -> int:
    from tirelay.tables import format_table
    from tirelay.policies import make_policy
    from tirelay.render import Renderer
    from tirelay.render.video import VideoWriter, pyav_h264_available

    if args.frames < 2:
        raise ValueError(f"--frames must be >= 2, got {args.frames}")
    if args.size % 2 or not 120 <= args.size <= 4096:
        raise ValueError(f"--size must be an even number of pixels in [120, 4096], got {args.size}")
    if not 1 <= args.worlds <= MAX_WORLDS:
        raise ValueError(f"--worlds must be in [1, {MAX_WORLDS}], got {args.worlds}")
    config = load_config(args)
    arrays = record(config, make_policy("heuristic", config), args.worlds, args.frames - 1, seed=0)

    def draw_all(sink=None) -> float:
        renderer = Renderer(arrays, config, size=args.size)  # fresh: background builds are counted
        buf = None
        t0 = time.perf_counter()
        for k in range(renderer.T):
            buf = renderer.frame(k, out=buf)
            if sink is not None:
                sink.write(buf)
        if sink is not None:
            sink.close()
        return renderer.T / (time.perf_counter() - t0)

    results = {"draw": draw_all()}
    h, w, _ = Renderer(arrays, config, size=args.size).frame_shape
    codecs = (["h264"] if pyav_h264_available() else []) + ["mp4v"]
    with tempfile.TemporaryDirectory() as tmp:
        for codec in codecs:
            video = VideoWriter(Path(tmp) / f"bench_{codec}.mp4", 20, w, h, codec)
            results[f"draw + encode ({video.description.split(' (')[0]})"] = draw_all(video)
    print(f"render benchmark: {args.worlds} world(s), {args.size} px tiles ({w}x{h} frames), {args.frames} "
          f"frames of a heuristic rollout per stage")
    print(format_table(["stage", "frames/s", "ms/frame"],
                       [[k, f"{v:.1f}", f"{1000 / v:.2f}"] for k, v in results.items()]))
    if not pyav_h264_available():
        print("(PyAV is not installed: no H.264 measurement; pip install av)")
    write_json(args.json, {"worlds": args.worlds, "size": args.size, "frames": args.frames,
                            "frame_shape": [h, w], "frames_per_s": results})
    return 0
