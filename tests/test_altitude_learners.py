"""Altitude control (altitude_mode="action", docs/model.md §13) beyond the env: every learner takes the 4-D
action box from the config and drives a_z, its checkpoint evaluates with (W, N, 4) actions, the rich
features and set encoder read the altitude segments, and the Gymnasium, PettingZoo and TorchRL
interfaces pass their own checkers with the wider action."""

from __future__ import annotations

import env_helpers
import numpy as np
import pytest
import torch
from tirelay.train.algos import make_learner
from tirelay.train.checkpoint import TrainedPolicy, load_policy
from tirelay.train.config import TrainConfig
from tirelay.train.evaluate import evaluate
from tirelay.train.networks.features import ObsFeatures, StateFeatures
from tirelay.train.networks.models import make_actor
from tirelay.train.runner import train

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.spec import obs_segments, state_segments

ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=12, altitude_mode="action")
A = 4
BASE = {"worlds": 8, "rollout_steps": 6, "steps": 8 * 6 * 2, "hidden": 16, "epochs": 1, "minibatches": 2, "eval_worlds": 2}
OFFPOLICY = {"warmup_steps": 16, "batch_size": 16, "buffer_size": 96}
VARIANTS = {
    "mappo": {"algo": "mappo"},
    "mixgreedy-rich-shared": {"algo": "mixgreedy", "features": "rich", "share_policy": True},
    "set-kickstart-shield": {"algo": "mappo", "encoder": "set", "pretrain": "heuristic", "pretrain_worlds": 2,
                                 "pretrain_rounds": 2, "pretrain_epochs": 1, "shield": True},
    "masac": dict(algo="masac", **OFFPOLICY),
    "maddpg": dict(algo="maddpg", **OFFPOLICY),
}


def stepped_env(cfg: RelayConfig = ENV, worlds: int = 6, steps: int = 4) -> RelayEnv:
    return env_helpers.stepped_env(cfg, worlds, steps, seed=5, policy_seed=2)


def a_z(actor, env: RelayEnv) -> torch.Tensor:
    """A one-replica actor's deterministic a_z in env's worlds now, (W, N)."""
    return TrainedPolicy(actor, env.config)(env)[..., 3]


@pytest.mark.parametrize("name", VARIANTS)
def test_every_learner_trains_and_evaluates_the_altitude_action(tmp_path, name):
    tc = TrainConfig(**BASE, **VARIANTS[name])
    probe = stepped_env()
    initial = a_z(make_learner(ENV, tc).actor, probe)
    learner = train(tmp_path, ENV, tc, progress=False)  # with the evaluation curve of the last iteration
    assert learner.iteration == 2
    assert not torch.allclose(a_z(learner.actor, probe), initial)  # the updates reached the a_z output

    policy, cfg = load_policy(tmp_path)
    assert cfg == ENV
    env = RelayEnv(cfg, 4, seed=77)
    env.reset()
    act = policy(env)
    assert act.shape == (4, ENV.n_uavs, A) and bool(torch.isfinite(act).all())
    assert float(act[..., 3].std()) > 0 and bool((act[..., 3].abs() <= 1).all())
    start = env.uav_alt.clone()
    for _ in range(3):
        env.step(policy(env))
    assert not torch.equal(env.uav_alt, start)
    stats = evaluate(cfg, lambda s: policy, 3).summary()  # what `tirelay eval --checkpoint` runs
    assert stats["return"]["n"] == 3 and np.isfinite(stats["return"]["mean"])


def test_a_policy_refuses_an_env_of_the_other_altitude_mode(tmp_path):
    train(tmp_path, ENV, TrainConfig(**BASE, **VARIANTS["mappo"]), progress=False)
    policy, _ = load_policy(tmp_path)
    with pytest.raises(ValueError, match="altitude_mode='action' \\(4 action components\\)"):
        policy(RelayEnv(ENV.replace(altitude_mode="fixed"), 2, seed=0))
    actor = make_actor(1, ENV, TrainConfig(algo="mappo", encoder="set", hidden=16))
    with pytest.raises(ValueError, match="built for altitude_mode='action'"):
        actor.for_env(ENV.replace(altitude_mode="fixed", n_uavs=3))


# ------------------------------------------------------------ features
def test_rich_features_read_the_altitude_segments():
    env = stepped_env()
    seg, obs = obs_segments(ENV), env.obs
    feats = ObsFeatures("rich", ENV)
    e = feats.entities(obs)
    assert e["own"].shape[-1] == feats.widths["own"] == ObsFeatures("rich", ENV.replace(altitude_mode="fixed")
                                                                    ).widths["own"] + 1
    torch.testing.assert_close(e["own"][..., seg["own_alt"].start], obs[..., seg["own_alt"].start])
    torch.testing.assert_close(e["own"][..., seg["time"].start], obs[..., seg["time"].start])
    torch.testing.assert_close(e["uav"][..., -1], obs[..., seg["uav_rel_alt"].slice])
    assert feats.flat(obs).shape[-1] == feats.dim
    # the power a GP link needs grows with the UAV's altitude at the same horizontal distance
    high = obs.clone()
    high[..., seg["own_alt"].slice] = 1.0
    low = obs.clone()
    low[..., seg["own_alt"].slice] = 0.0
    assert bool((feats.entities(high)["gp"][..., 5] >= feats.entities(low)["gp"][..., 5]).all())
    assert bool((feats.entities(high)["gp"][..., 5] > feats.entities(low)["gp"][..., 5]).any())

    sf = StateFeatures("rich", ENV)
    tokens = sf.entities(env.state)["uav"]
    assert tokens.shape[-1] == sf.widths["uav"]
    torch.testing.assert_close(tokens[..., -1], env.state[:, state_segments(ENV)["uav_alt"].slice])
    assert sf.flat(env.state).shape[-1] == sf.dim


# ------------------------------------------------------------ interfaces
def test_gym_env_and_vector_env_take_the_4d_action():
    from gymnasium.utils.env_checker import check_env

    from tirelay.gym_env import RelayGymEnv, RelayVectorEnv

    env = RelayGymEnv(ENV)
    assert env.action_space.shape == (ENV.n_uavs, A)
    check_env(env, skip_render_check=True)
    vec = RelayVectorEnv(3, ENV, seed=0)
    assert vec.action_space.shape == (3, ENV.n_uavs, A)
    vec.reset()
    obs, *_ = vec.step(vec.action_space.sample())
    assert obs.shape == (3, ENV.n_uavs, ENV.obs_dim)


def test_pettingzoo_env_passes_its_api_test_with_the_4d_action():
    from pettingzoo.test import parallel_api_test

    from tirelay.pettingzoo_env import RelayParallelEnv

    env = RelayParallelEnv(ENV, seed=0)
    assert all(env.action_space(a).shape == (A,) for a in env.possible_agents)
    parallel_api_test(env, num_cycles=30)
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"\(4,\)"):
        env.step({"uav_0": np.zeros(3)})


def test_torchrl_env_passes_its_spec_check_with_the_4d_action():
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from tirelay.torchrl import RelayTorchRLEnv

    env = RelayTorchRLEnv(ENV, num_worlds=3, seed=0)
    assert env.action_spec[env.group, "action"].shape == (3, ENV.n_uavs, A)
    check_env_specs(env)
