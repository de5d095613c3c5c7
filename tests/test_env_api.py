"""RelayEnv's API: shapes, dtypes, reused buffers, clear errors for bad input."""

import pytest
import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.spec import obs_segments
from tirelay.types import INFO_DOC


@pytest.fixture(scope="module")
def env():
    return RelayEnv(RelayConfig(), 4, seed=0)


def hover(env, power=30.0):
    a = torch.zeros(env.num_worlds, env.config.n_uavs, 3)
    a[..., 2] = power
    return a


def test_step_returns_documented_shapes_and_dtypes(env):
    c = env.config
    res = env.step(hover(env))
    assert res.obs.shape == (4, c.n_uavs, c.obs_dim) and res.obs.dtype == torch.float32
    assert res.state.shape == (4, c.state_dim)
    assert res.reward.shape == (4,)
    assert res.terminated.shape == (4, c.n_uavs) and res.terminated.dtype == torch.bool
    assert res.truncated.dtype == torch.bool
    assert set(res.info) == set(INFO_DOC)
    assert res.info["p_ug"].shape == (4, c.n_uavs, c.n_ground)
    assert res.info["link_uu"].dtype == torch.bool and res.info["live_uavs"].dtype == torch.int32
    assert res.obs.is_contiguous() and res.state.is_contiguous()


def test_returned_tensors_are_reused_buffers(env):
    first = env.step(hover(env)).obs
    kept = first.clone()
    second = env.step(hover(env, 45.0)).obs
    assert second.data_ptr() == first.data_ptr()
    assert not torch.equal(kept, second)


def test_non_finite_action_names_world_and_agent(env):
    a = hover(env)
    a[2, 1, 0] = float("nan")
    with pytest.raises(ValueError, match=r"actions\[2, 1\] is not finite.*world 2, agent uav_1"):
        env.step(a)


def test_wrong_action_shape_is_rejected(env):
    with pytest.raises(ValueError, match=r"shape \(W, N, A\) = \(4, 3, 3\)"):
        env.step(torch.zeros(4, 3))


def test_actions_of_other_dtypes_and_layouts_and_with_grad_are_accepted(env):
    a = hover(env).double().transpose(0, 1).contiguous().transpose(0, 1)  # non-contiguous float64
    env.step(a)
    g = hover(env).requires_grad_(True)
    env.step(g)
    assert g.grad is None


def test_bad_num_worlds_is_rejected():
    with pytest.raises(ValueError, match="num_worlds must be an integer >= 1"):
        RelayEnv(RelayConfig(), 0)


def test_uneven_population_split_is_rejected():
    with pytest.raises(ValueError, match="cannot be split evenly among 3 replica seeds"):
        RelayEnv(RelayConfig(), 4, seed=[1, 2, 3])


def test_reset_without_seed_starts_fresh_episodes_and_with_seed_replays():
    env = RelayEnv(RelayConfig(), 2, seed=9)
    first = env.gp_pos.clone()
    env.reset()
    assert env.episode.tolist() == [1, 1]
    assert not torch.equal(first, env.gp_pos)
    env.reset(seed=9)
    assert env.episode.tolist() == [0, 0] and torch.equal(first, env.gp_pos)


def test_truncation_autoresets_in_the_same_step():
    env = RelayEnv(RelayConfig(max_steps=5), 3, seed=1)
    for _ in range(4):
        assert not env.step(hover(env)).truncated.any()
    res = env.step(hover(env))
    assert res.truncated.all() and res.info["done"].all()
    assert env.t.tolist() == [0, 0, 0] and env.episode.tolist() == [1, 1, 1]
    assert (res.info["episode_length"] == 5).all()
    assert not torch.equal(res.info["final_obs"], res.obs)
    t = obs_segments(env.config)["time"].start
    assert (res.obs[:, :, t] == 0).all()  # time fraction of a fresh episode
    assert torch.allclose(res.info["final_obs"][:, :, t], torch.ones(3, 3))


def test_empty_batteries_terminate_uavs_and_then_the_world():
    env = RelayEnv(RelayConfig(battery_mah=100.0), 2, seed=3)
    a = hover(env, 50.0)  # 4 + 100 mAh per step: empty after one step
    res = env.step(a)
    assert res.terminated.all() and res.info["done"].all() and not res.truncated.any()
    assert (res.info["final_obs"] == 0).all()  # dead UAVs observe zeros
    assert env.alive.all()  # already reset


def test_non_finite_action_is_caught_in_a_large_batch_too():
    env = RelayEnv(RelayConfig(), 4096, seed=0)  # 36,864 values: checked by the kernel
    a = hover(env)
    a[4000, 2, 2] = float("inf")
    before = env.uav_pos.clone()
    with pytest.raises(ValueError, match=r"actions\[4000, 2\] is not finite"):
        env.step(a)
    assert torch.equal(env.uav_pos, before)  # nothing moved
    a[4000, 2, 2] = 30.0
    env.step(a)


def test_state_dict_restores_the_simulator_exactly():
    cfg = RelayConfig(max_steps=8)
    env = RelayEnv(cfg, 5, seed=3)
    for _ in range(5):
        env.step(hover(env))
    saved = env.state_dict()
    after = [env.step(hover(env)).reward.clone() for _ in range(6)]
    other = RelayEnv(cfg, 5, seed=99)
    other.load_state_dict(saved)
    again = [other.step(hover(other)).reward.clone() for _ in range(6)]
    assert all(torch.equal(a, b) for a, b in zip(after, again))
    with pytest.raises(ValueError, match="does not fit this env"):
        RelayEnv(cfg, 4, seed=3).load_state_dict(saved)


@pytest.mark.slow
def test_the_profiling_step_with_every_phase_is_the_step_and_a_phase_left_out_is_skipped():
    from tirelay.bench import fixed_actions
    from tirelay.kernels import world as K

    cfg = RelayConfig(n_uavs=3, n_ground=4, max_steps=6, n_nfz=(1, 3))
    a, b = RelayEnv(cfg, 8, seed=2), RelayEnv(cfg, 8, seed=2)
    acts = fixed_actions(cfg, 8)
    for _ in range(9):  # through an autoreset
        a.step(acts)
        b.profile_step(acts, K.ALL_PHASES)
    for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
        assert torch.equal(x, y)
    assert torch.equal(a.obs, b.obs) and torch.equal(a.info["p_ug"], b.info["p_ug"])
    before = b.obs.clone()
    b.profile_step(acts, K.ALL_PHASES & ~K.PH_OBS)
    assert torch.equal(b.obs, before)  # observations not written
    a.step(acts)
    assert not torch.equal(a.obs, before)


def test_an_env_state_saved_under_the_layout_before_interference_loads_and_steps_on():
    from tirelay.env import region_view
    from tirelay.kernels.layout import Layout

    cfg = RelayConfig(max_steps=20)
    env = RelayEnv(cfg, 6, seed=4)
    acts = torch.zeros(6, cfg.n_uavs, 3)
    acts[..., 0], acts[..., 2] = 0.05, 33.0
    for _ in range(7):
        env.step(acts)
    old = Layout(cfg, 6, version=1)  # the state as a checkpoint from before docs/model.md §14 holds it
    saved = {b: torch.zeros(n, dtype=env._buf[b].dtype) for b, n in old.sizes.items()}
    for name in old.regions:
        region_view(old, saved, name).copy_(env.world_regions()[name])
    assert {b: t.numel() for b, t in saved.items()} != {b: t.numel() for b, t in env._buf.items()}
    fresh = RelayEnv(cfg, 6, seed=99)
    fresh.load_state_dict({f"buf_{b}": t for b, t in saved.items()})
    for _ in range(20):  # across the reset too
        a, b = env.step(acts), fresh.step(acts)
        assert torch.equal(a.obs, b.obs) and torch.equal(a.reward, b.reward)
    with pytest.raises(ValueError, match="env state does not fit this env"):
        fresh.load_state_dict({f"buf_{b}": t[:-1] for b, t in saved.items()})
