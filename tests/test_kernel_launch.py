"""Kernels bound to an env's buffers (tirelay.kernels.launch) launch the same kernel as Taichi's ordinary call."""

import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.kernels import world
from tirelay.kernels.launch import bind


def random_actions(cfg, W, gen):
    low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
    return low + torch.rand(W, cfg.n_uavs, cfg.act_dim, generator=gen) * (high - low)


def test_bound_step_and_reset_equal_the_ordinary_kernel_call_bit_for_bit():
    cfg = RelayConfig(n_uavs=4, n_ground=6, max_steps=40, nfz_mode="block")
    bound, ordinary = RelayEnv(cfg, 5, seed=11), RelayEnv(cfg, 5, seed=11)
    gen = torch.Generator().manual_seed(0)
    for t in range(120):  # three episodes: autoresets included
        a = random_actions(cfg, 5, gen)
        bound.step(a)
        ordinary._take_actions(a)
        world.step_kernel(*ordinary._args(), ordinary._serial)
        for name, buf in bound._buf.items():
            assert torch.equal(buf, ordinary._buf[name]), (t, name)
    bound.reset()
    ordinary._views["episode"].add_(1)  # what reset() does before its kernel
    world.reset_kernel(*ordinary._args(), ordinary._serial)
    for name, buf in bound._buf.items():
        assert torch.equal(buf, ordinary._buf[name]), name


def test_a_binding_follows_its_buffers_contents_after_load_state_dict():
    cfg = RelayConfig()
    env, other = RelayEnv(cfg, 3, seed=1), RelayEnv(cfg, 3, seed=2)
    gen = torch.Generator().manual_seed(1)
    for _ in range(7):
        other.step(random_actions(cfg, 3, gen))
    env.load_state_dict(other.state_dict())  # copies into the bound buffers
    a = random_actions(cfg, 3, gen)
    assert torch.equal(env.step(a).obs, other.step(a).obs)


def test_tensors_a_binding_cannot_hold_fall_back_to_the_ordinary_call():
    env = RelayEnv(RelayConfig(), 2, seed=0)
    f, i, b = env._args()
    gapped = torch.zeros(2 * f.numel())[::2]  # not contiguous: Taichi's own call must see (and refuse) it
    launch = bind(world.step_kernel, gapped, i, b, env._serial)
    try:
        launch()
    except ValueError as e:
        assert "contiguous" in str(e)
    else:
        raise AssertionError("a non-contiguous buffer was launched")
