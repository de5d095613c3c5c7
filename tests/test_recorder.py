"""The Recorder captures what a renderer needs, including each episode's last frame."""

import numpy as np
import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.render.recorder import Recorder


def record(cfg, worlds, steps, seed=0):
    env = RelayEnv(cfg, 4, seed=seed)
    rec = Recorder(env, worlds)
    _, state = env.reset(seed=seed)
    rec.capture(state)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        a = torch.rand((4, cfg.n_uavs, 3), generator=gen) * 0.2 - 0.1
        a[..., 2] = 35.0
        rec.capture(env.step(a))
    return env, rec.arrays()


def test_frames_follow_the_env_state():
    cfg = RelayConfig(max_steps=50)
    env, a = record(cfg, [1, 3], steps=7)
    assert a["uav_pos"].shape == (8, 2, cfg.n_uavs, 2)
    np.testing.assert_array_equal(a["uav_pos"][-1], env.uav_pos[[1, 3]].numpy())
    np.testing.assert_array_equal(a["gp_pos"][-1], env.gp_pos[[1, 3]].numpy())
    assert a["t"][:, 0].tolist() == list(range(8))


def test_last_frame_of_an_episode_shows_that_episode_not_the_next():
    cfg = RelayConfig(max_steps=5)
    env, a = record(cfg, [0], steps=6)
    assert a["done"][5, 0] and a["t"][5, 0] == 5  # the old episode's last state
    assert a["t"][6, 0] == 1
    # its explore grid holds every visit of the episode: one per UAV per step
    assert a["explore"][5, 0].sum() == 5 * cfg.n_uavs
    assert a["explore"][6, 0].sum() == cfg.n_uavs  # the new episode's first step
