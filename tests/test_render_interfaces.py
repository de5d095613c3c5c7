"""render_mode="rgb_array" in every interface: the live frame is the renderer's frame of the
same rollout, Gymnasium's and PettingZoo's checkers pass with rendering, RecordVideo and
SB3's recipe (make_vec_env, PPO, VecVideoRecorder) write playable videos unchanged."""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np
import pytest
import torch

import tirelay  # noqa: F401  (registers tirelay/Relay-v0)
from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.gym_env import RelayGymEnv, RelayVectorEnv
from tirelay.render.live import RENDER_FPS
from tirelay.pettingzoo_env import RelayParallelEnv, env as aec_env
from tirelay.render.recorder import Recorder
from tirelay.render import Renderer

CFG = RelayConfig(n_uavs=2, n_ground=3, max_steps=12)


def actions(k: int) -> np.ndarray:
    g = torch.Generator().manual_seed(k)
    lo, hi = torch.tensor(CFG.action_low), torch.tensor(CFG.action_high)
    return (lo + torch.rand((CFG.n_uavs, 3), generator=g) * (hi - lo)).numpy()


def offline_tiles(seed: int, steps: int, size: int = 360) -> list[np.ndarray]:
    """What `tirelay render` draws of the same rollout: RGB tile of world 0 after each step."""
    sim = RelayEnv(CFG, 1, seed=seed)
    rec = Recorder(sim, [0])
    _, state = sim.reset(seed=seed)
    rec.capture(state)
    out = []
    for k in range(steps):
        rec.capture(sim.step(torch.from_numpy(actions(k))[None]))
        r = Renderer(rec.frames, CFG, size=size, trail_steps=20)
        out.append(r.tile(r.T - 1, 0)[:, :, ::-1])
    return out


def test_the_gym_frame_is_the_renderers_frame_of_the_same_rollout_across_an_episode_end():
    env = RelayGymEnv(CFG, render_mode="rgb_array")
    env.reset(seed=3)
    steps = CFG.max_steps + 4  # through the end of the first episode into the second
    want = offline_tiles(3, CFG.max_steps)
    for k in range(steps):
        _, _, term, trunc, _ = env.step(actions(k))
        img = env.render()
        assert img.shape == (360, 360, 3) and img.dtype == np.uint8
        if k < CFG.max_steps:
            assert np.array_equal(img, want[k]), k  # the episode's last frame included (its final state)
        if term or trunc:
            env.reset()
    assert env.metadata["render_fps"] == RENDER_FPS


def test_render_without_a_mode_returns_none_and_a_bad_mode_is_refused():
    env = RelayGymEnv(CFG)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None
    with pytest.raises(ValueError, match="render_mode must be None or one of"):
        RelayGymEnv(CFG, render_mode="human")


def test_gymnasiums_checker_passes_with_its_render_check():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("tirelay/Relay-v0", render_mode="rgb_array", config=CFG).unwrapped  # with its spec: every mode
    check_env(env, skip_render_check=False)


def test_record_video_writes_a_playable_mp4_of_the_episode(tmp_path):
    from gymnasium.wrappers import RecordVideo

    pytest.importorskip("moviepy")
    env = RecordVideo(gym.make("tirelay/Relay-v0", render_mode="rgb_array", config=CFG), str(tmp_path / "videos"),
                      episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done, k = False, 0
    while not done:
        _, _, term, trunc, _ = env.step(actions(k))
        done, k = term or trunc, k + 1
    env.close()
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1
    cap = cv2.VideoCapture(str(videos[0]))
    ok, frame = cap.read()
    assert ok and frame.shape == (360, 360, 3)
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == CFG.max_steps + 1  # the reset frame and every step


def test_rgb_array_list_collects_the_frames_since_the_last_render():
    env = gym.make("tirelay/Relay-v0", render_mode="rgb_array_list", config=CFG)
    env.reset(seed=0)
    for k in range(3):
        env.step(actions(k))
    frames = env.render()
    assert len(frames) == 4 and all(f.shape == (360, 360, 3) for f in frames)


def test_the_vector_env_renders_each_world_or_the_chosen_ones():
    env = gym.make_vec("tirelay/Relay-v0", num_envs=3, render_mode="rgb_array", config=CFG)
    env.reset(seed=5)
    env.step(np.stack([actions(0)] * 3))
    frames = env.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    assert all(f.shape == (360, 360, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # different worlds
    some = RelayVectorEnv(3, CFG, render_mode="rgb_array", render_worlds=[2], render_size=240)
    some.reset(seed=5)
    some.step(np.stack([actions(0)] * 3))
    (only,) = some.render()
    assert only.shape == (240, 240, 3)


def test_the_pettingzoo_frame_is_the_gym_frame_and_its_api_and_render_tests_pass():
    from pettingzoo.test import parallel_api_test, render_test

    par = RelayParallelEnv(CFG, seed=7, render_mode="rgb_array")
    single = RelayGymEnv(CFG, render_mode="rgb_array")
    par.reset(seed=7)
    single.reset(seed=7)
    for k in range(4):
        par.step({a: actions(k)[i] for i, a in enumerate(par.agents)})
        single.step(actions(k))
        assert np.array_equal(par.render(), single.render())
    parallel_api_test(RelayParallelEnv(CFG, seed=0, render_mode="rgb_array"), num_cycles=30)
    with pytest.warns(UserWarning, match="renders off-screen"):
        render_test(lambda render_mode=None: aec_env(CFG, seed=0, render_mode=render_mode))


def test_sb3s_standard_recipe_trains_and_records_a_video_unchanged(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("moviepy")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecVideoRecorder

    venv = make_vec_env("tirelay/Relay-v0", n_envs=4, env_kwargs={"config": CFG})  # render_mode="rgb_array"
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0).learn(128)
    rec = VecVideoRecorder(venv, str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=20)
    obs = rec.reset()
    for _ in range(21):
        obs, _, _, _ = rec.step(model.predict(obs, deterministic=True)[0])
    rec.close()
    (video,) = tmp_path.glob("*.mp4")
    cap = cv2.VideoCapture(str(video))
    ok, frame = cap.read()
    assert ok and frame.shape[0] == frame.shape[1] == 720  # DummyVecEnv tiles 4 worlds 2 x 2
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) >= 20
