"""Branching worlds (`copy_worlds`): clones replay their source exactly with the same randomness,
draw their own future without it, and the kernels and the reference branch alike."""

from __future__ import annotations

import pytest
import torch

from test_kernels_match_reference import STATE_VIEWS, assert_same, random_actions
from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.reference import ReferenceEnv

CFG = RelayConfig(max_steps=40, n_nfz=(1, 4))


def world_outputs(env, res, w):
    """Everything observable of world w after a step: outputs, info and state views."""
    out = {"obs": res.obs[w], "state": res.state[w], "reward": res.reward[w], "terminated": res.terminated[w],
           "truncated": res.truncated[w]}
    out.update({f"info[{k}]": v[w] for k, v in res.info.items()})
    out.update({view: getattr(env, view)[w] for view in STATE_VIEWS})
    return {k: v.clone() for k, v in out.items()}


def stepped(env_cls, cfg, worlds, steps, seed, action_seed=1):
    env = env_cls(cfg, worlds, seed=seed)
    gen = torch.Generator().manual_seed(action_seed)
    for _ in range(steps):
        env.step(random_actions(gen, worlds, cfg.n_uavs, cfg))
    return env


@pytest.mark.parametrize("env_cls", [RelayEnv, ReferenceEnv])
def test_a_clone_with_the_same_randomness_replays_its_source_bit_for_bit_across_its_reset(env_cls):
    env = stepped(env_cls, CFG, worlds=5, steps=7, seed=3)
    env.copy_worlds([1, 1], [3, 4], same_randomness=True)
    gen = torch.Generator().manual_seed(9)
    resets = 0
    for t in range(CFG.max_steps + 15):  # a whole episode, the same-step reset and beyond
        a = random_actions(gen, 5, CFG.n_uavs, CFG)
        a[3] = a[1]
        a[4] = a[1]
        res = env.step(a)
        want = world_outputs(env, res, 1)
        for clone in (3, 4):
            for name, got in world_outputs(env, res, clone).items():
                assert torch.equal(got, want[name]), f"step {t}: {name} of clone {clone} differs from its source"
        resets += int(res.info["done"][1])
    assert resets == 1


def test_a_clone_into_another_env_replays_its_source_and_leaves_the_other_worlds_as_they_were():
    src = stepped(RelayEnv, CFG, worlds=3, steps=5, seed=0)
    dst = stepped(RelayEnv, CFG, worlds=8, steps=11, seed=42)
    untouched = {view: getattr(dst, view)[[0, 1, 3, 4, 5, 7]].clone() for view in STATE_VIEWS}
    dst.copy_worlds(torch.tensor([2, 0]), torch.tensor([6, 2]), from_env=src, same_randomness=True)
    for view, before in untouched.items():
        assert torch.equal(getattr(dst, view)[[0, 1, 3, 4, 5, 7]], before), view
    assert torch.equal(dst.obs[6], src.obs[2]) and torch.equal(dst.state[2], src.state[0])
    gen = torch.Generator().manual_seed(5)
    for t in range(2 * CFG.max_steps):
        a = random_actions(gen, 3, CFG.n_uavs, CFG)
        b = torch.zeros(8, CFG.n_uavs, CFG.act_dim)
        b[6], b[2] = a[2], a[0]
        rs, rd = src.step(a), dst.step(b)
        for w_src, w_dst in ((2, 6), (0, 2)):
            want, got = world_outputs(src, rs, w_src), world_outputs(dst, rd, w_dst)
            for name in want:
                assert torch.equal(got[name], want[name]), f"step {t}: {name} of world {w_dst} differs"


@pytest.mark.parametrize("env_cls", [RelayEnv, ReferenceEnv])
def test_a_clone_with_fresh_randomness_starts_as_its_source_and_draws_its_own_future(env_cls):
    env = stepped(env_cls, CFG, worlds=4, steps=6, seed=1)
    env.copy_worlds([0], [2])
    for view in STATE_VIEWS:
        assert torch.equal(getattr(env, view)[2], getattr(env, view)[0]), view
    assert torch.equal(env.obs[2], env.obs[0])
    a = torch.zeros(4, CFG.n_uavs, CFG.act_dim)
    a[..., 2] = 30.0
    res = env.step(a)
    assert torch.equal(env.uav_pos[2], env.uav_pos[0])  # the same actions move them alike
    assert not torch.equal(res.info["p_ug"][2], res.info["p_ug"][0])  # but their links fade apart
    for _ in range(30):
        env.step(a)
    assert not torch.equal(env.gp_pos[2], env.gp_pos[0])  # and their GPs turn apart


def test_kernels_match_the_reference_after_copies_within_and_between_envs():
    cfg = RelayConfig(max_steps=25, n_nfz=(0, 5), nfz_mode="block")
    fast, ref = (stepped(cls, cfg, worlds=6, steps=9, seed=7) for cls in (RelayEnv, ReferenceEnv))
    fast_b, ref_b = (stepped(cls, cfg, worlds=4, steps=3, seed=8) for cls in (RelayEnv, ReferenceEnv))
    gen = torch.Generator().manual_seed(2)
    for t in range(40):
        if t % 10 == 0:
            for env, other in ((fast, fast_b), (ref, ref_b)):
                env.copy_worlds([0, 0, 5, 2], [1, 2, 4, 0])  # overlapping: reads the state before the call
                env.copy_worlds([3], [5], from_env=other, same_randomness=True)
                other.copy_worlds([1, 4], [3, 0], from_env=env)
        a, b = random_actions(gen, 6, cfg.n_uavs, cfg), random_actions(gen, 4, cfg.n_uavs, cfg)
        f, r = fast.step(a), ref.step(a)
        fb, rb = fast_b.step(b), ref_b.step(b)
        for got, want in ((f, r), (fb, rb)):
            for field in ("obs", "state", "reward", "terminated", "truncated"):
                assert_same(f"step {t} {field}", getattr(got, field), getattr(want, field))
            assert_same(f"step {t} p_ug", got.info["p_ug"], want.info["p_ug"])
        for view in STATE_VIEWS:
            assert_same(f"step {t} {view}", getattr(fast, view), getattr(ref, view))
            assert_same(f"step {t} {view} (b)", getattr(fast_b, view), getattr(ref_b, view))


@pytest.mark.parametrize("env_cls", [RelayEnv, ReferenceEnv])
@pytest.mark.parametrize("src, dst, error, words", [
    ([0, 4], [1, 2], IndexError, "src[1] = 4 is not a world of an env of 4 worlds"),
    ([0], [-1], IndexError, "dst[0] = -1"),
    ([0, 1], [2], ValueError, "same length"),
    ([0, 1], [2, 2], ValueError, "dst names world 2 more than once"),
    ([0.5], [1], TypeError, "integer world indices"),
    (torch.tensor([True]), [1], TypeError, "integer world indices"),
])
def test_bad_indices_give_one_clear_error(env_cls, src, dst, error, words):
    env = env_cls(RelayConfig(max_steps=10), 4, seed=0)
    with pytest.raises(error, match=words.replace("[", r"\[").replace("]", r"\]")):
        env.copy_worlds(src, dst)


def test_worlds_copy_only_between_envs_of_the_same_config():
    env, other = RelayEnv(RelayConfig(), 2), RelayEnv(RelayConfig(n_ground=6), 2)
    with pytest.raises(ValueError, match="fields that differ: n_ground"):
        env.copy_worlds([0], [1], from_env=other)
    with pytest.raises(TypeError, match="from_env must be a RelayEnv"):
        env.copy_worlds([0], [1], from_env=ReferenceEnv(RelayConfig(), 2))


def test_the_planner_pages_branching_snippet_runs_and_makes_clones():
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "planner.md").read_text()
    code = re.findall(r"```python\n(.*?)```", page, flags=re.S)[0]
    scope: dict = {}
    exec(compile(code, "docs/planner.md", "exec"), scope)
    real, futures = scope["real"], scope["futures"]
    for view in STATE_VIEWS:
        assert torch.equal(getattr(futures, view), getattr(real, view).repeat_interleave(16, 0)), view
