"""The Gymnasium and PettingZoo interfaces: the ecosystems' own checks, then our promises."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers.vector import RecordEpisodeStatistics
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import tirelay  # noqa: F401  (registers tirelay/Relay-v0)
from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.gym_env import RelayGymEnv, RelayVectorEnv
from tirelay.pettingzoo_env import RelayParallelEnv
from tirelay.pettingzoo_env import env as aec_env

SHORT = RelayConfig(max_steps=7)  # truncation comes quickly
DRAINING = RelayConfig(battery_mah=300.0)  # batteries empty mid-episode, at different steps
DESTROY = RelayConfig(nfz_mode="destroy", n_nfz=8, nfz_r_min=0.15, nfz_r_max=0.3)
MIXED = RelayConfig(n_uavs=3, max_steps=12, battery_mah=100.0)  # both ends within 12 steps


def random_actions(cfg: RelayConfig, rng: np.random.Generator, *lead: int) -> np.ndarray:
    """Uniform actions in the config's bounds: (*lead, N, 3) float32."""
    low, high = np.array(cfg.action_low), np.array(cfg.action_high)
    return (low + rng.random((*lead, cfg.n_uavs, 3)) * (high - low)).astype(np.float32)


@contextlib.contextmanager
def warnings_as_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", category=DeprecationWarning)  # Taichi's, not ours
        yield


# ------------------------------------------------------------ PettingZoo

@pytest.mark.parametrize("cfg", [RelayConfig(), SHORT, DRAINING, DESTROY], ids=["default", "short", "draining", "destroy"])
def test_parallel_env_passes_pettingzoo_api_and_seed_tests(cfg):
    with warnings_as_errors():
        parallel_api_test(RelayParallelEnv(cfg, seed=1), num_cycles=1000)
        parallel_seed_test(lambda: RelayParallelEnv(cfg))


def test_aec_version_passes_pettingzoo_api_test():
    with warnings_as_errors():
        warnings.filterwarnings("ignore", message="Observation numpy array is all zeros")  # dead UAVs (docs/model.md §9)
        api_test(aec_env(DRAINING, seed=1), num_cycles=1000)


def test_parallel_spaces_follow_the_config():
    cfg = RelayConfig(n_uavs=4, move_max=0.2, power_min_dbm=10.0, power_max_dbm=40.0)
    env = RelayParallelEnv(cfg, seed=0)
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2", "uav_3"]
    act = env.action_space("uav_2")
    assert act.dtype == np.float32 and act.shape == (3,)
    np.testing.assert_array_equal(act.low, np.float32(cfg.action_low))
    np.testing.assert_array_equal(act.high, np.float32(cfg.action_high))
    obs_space = env.observation_space("uav_0")
    assert (obs_space.shape, obs_space.dtype, obs_space.low.min(), obs_space.high.max()) == ((cfg.obs_dim,), np.float32, -1, 1)
    obs, _ = env.reset()
    assert all(o in obs_space for o in obs.values())
    assert env.state().shape == (cfg.state_dim,) and env.state() in env.state_space


def test_agents_leave_when_their_battery_empties_and_never_return():
    cfg = RelayConfig(battery_mah=300.0, n_uavs=3)
    env = RelayParallelEnv(cfg, seed=2)
    env.reset()
    full_power = np.array([0.0, 0.0, cfg.power_max_dbm], np.float32)  # 100 W: ~100 mAh per step
    hover = np.zeros(3, np.float32)  # ~4 mAh per step
    gone, history = set(), []
    while env.agents:
        before = list(env.agents)
        _, _, term, trunc, _ = env.step({a: full_power if a == "uav_0" else hover for a in env.agents})
        assert set(term) == set(before)
        for a in before:
            assert (a in env.agents) == (not term[a] and not trunc[a])
        gone |= {a for a in before if term[a]}
        assert not gone & set(env.agents), "an agent came back"
        history.append(list(env.agents))
    assert history[2] == ["uav_1", "uav_2"], "uav_0 should leave alone after 3 steps at full power"
    assert history[-1] == [] and gone == set(env.possible_agents)


def test_parallel_rewards_and_observations_equal_relayenv_for_the_same_actions():
    sim = RelayEnv(DRAINING, 1, seed=7)
    env = RelayParallelEnv(DRAINING, seed=7)
    obs, _ = env.reset()
    np.testing.assert_array_equal(np.stack(list(obs.values())), sim.reset(seed=7)[0][0].numpy())
    rng = np.random.default_rng(0)
    while env.agents:
        a = random_actions(DRAINING, rng, 1)
        before = list(env.agents)
        obs, rew, term, _, _ = env.step({ag: a[0, i] for i, ag in enumerate(env.possible_agents) if ag in before})
        res = sim.step(torch.from_numpy(a))
        want_obs = (res.info["final_obs"] if res.info["done"][0] else res.obs)[0].numpy()
        assert env.state() in env.state_space
        for ag in before:
            i = env.possible_agents.index(ag)
            assert rew[ag] == float(res.reward[0])
            assert term[ag] == bool(res.terminated[0, i])
            np.testing.assert_array_equal(obs[ag], want_obs[i])


def test_last_step_returns_the_final_observation_and_reset_starts_a_fresh_episode():
    env, sim = RelayParallelEnv(SHORT, seed=3), RelayEnv(SHORT, 1, seed=3)
    first, _ = env.reset()
    zero = np.zeros((1, SHORT.n_uavs, 3), np.float32)
    for _ in range(SHORT.max_steps):
        obs, _, _, trunc, infos = env.step({})  # missing agents hover at minimum power
        res = sim.step(torch.from_numpy(zero))
    assert env.agents == [] and all(trunc.values())
    assert infos["uav_0"]["episode_length"] == SHORT.max_steps
    np.testing.assert_array_equal(obs["uav_1"], res.info["final_obs"][0, 1].numpy())
    np.testing.assert_array_equal(env.state(), res.info["final_state"][0].numpy())
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    fresh, _ = env.reset()
    assert not np.array_equal(fresh["uav_0"], obs["uav_0"]) and not np.array_equal(fresh["uav_0"], first["uav_0"])
    np.testing.assert_array_equal(fresh["uav_0"], res.obs[0, 0].numpy())  # the world's next episode
    assert env.agents == env.possible_agents


def test_parallel_env_rejects_unknown_agents_and_wrong_shapes():
    env = RelayParallelEnv(seed=0)
    env.reset()
    with pytest.raises(KeyError, match="uav_9"):
        env.step({"uav_9": np.zeros(3)})
    with pytest.raises(ValueError, match=r"\(3,\)"):
        env.step({"uav_0": np.zeros(2)})


# ------------------------------------------------------------ Gymnasium, single env

def test_gym_env_passes_check_env_unwrapped_and_through_make():
    env = gymnasium.make("tirelay/Relay-v0", config=MIXED)
    with warnings_as_errors():
        check_env(env.unwrapped)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    messages = [str(w.message) for w in caught if w.category is not DeprecationWarning]
    assert all("different from the unwrapped" in m for m in messages), messages  # make()'s wrappers


def test_make_passes_kwargs_and_spaces_follow_the_config():
    cfg = RelayConfig(n_uavs=2, power_max_dbm=30.0)
    env = gymnasium.make("tirelay/Relay-v0", config=cfg)
    assert env.unwrapped.config == cfg
    assert env.observation_space == gymnasium.spaces.Box(-1, 1, (2, cfg.obs_dim), np.float32)
    np.testing.assert_array_equal(env.action_space.low, np.float32([cfg.action_low] * 2))
    np.testing.assert_array_equal(env.action_space.high, np.float32([cfg.action_high] * 2))


def test_gym_reset_with_a_seed_equals_relayenv_with_that_seed():
    env = RelayGymEnv(DRAINING)
    for seed in (0, 11, 2**31 + 5):
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, RelayEnv(DRAINING, 1, seed=seed).reset(seed=seed)[0][0].numpy())
        assert info == {}


def test_gym_same_seed_same_trajectory_and_unseeded_resets_continue():
    def run(env, seed):
        rng, out = np.random.default_rng(1), []
        for s in (seed, None, None):
            out.append(env.reset(seed=s)[0])
            for _ in range(5):
                out.append(env.step(random_actions(MIXED, rng))[0])
        return out

    a, b = run(RelayGymEnv(MIXED), 4), run(RelayGymEnv(MIXED), 4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], a[6]) and not np.array_equal(a[6], a[12])  # fresh episodes


def test_gym_episode_ends_with_its_totals_and_terminates_only_when_all_uavs_are_dead():
    env, rng = RelayGymEnv(MIXED), np.random.default_rng(3)
    seen = set()
    for seed in range(6):
        env.reset(seed=seed)
        total, steps = 0.0, 0
        while True:
            _, r, term, trunc, info = env.step(random_actions(MIXED, rng))
            total, steps = total + r, steps + 1
            assert term == (info["live_uavs"] == 0) and not (term and trunc)
            if term or trunc:
                break
            assert "episode_return" not in info
        seen.add("term" if term else "trunc")
        assert trunc == (steps == MIXED.max_steps and info["live_uavs"] > 0)
        assert info["episode_length"] == steps
        assert info["episode_return"] == pytest.approx(total, rel=1e-5, abs=1e-4)
    assert seen == {"term", "trunc"}


def test_unseeded_first_resets_draw_a_random_seed():
    assert not np.array_equal(RelayGymEnv().reset()[0], RelayGymEnv().reset()[0])
    a, b = RelayParallelEnv().reset()[0], RelayParallelEnv().reset()[0]
    assert not np.array_equal(a["uav_0"], b["uav_0"])
    c, d = RelayParallelEnv(seed=3).reset()[0], RelayParallelEnv(seed=3).reset()[0]
    np.testing.assert_array_equal(c["uav_0"], d["uav_0"])


def test_gym_env_rejects_a_broadcastable_action():
    env = RelayGymEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        env.step(np.zeros(3, np.float32))


# ------------------------------------------------------------ Gymnasium, vector env

def test_vector_env_spaces_and_metadata():
    env = RelayVectorEnv(4, MIXED)
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert env.single_observation_space == RelayGymEnv(MIXED).observation_space
    assert env.observation_space.shape == (4, MIXED.n_uavs, MIXED.obs_dim)
    assert env.action_space.shape == (4, MIXED.n_uavs, 3) and env.action_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    _, rew, term, trunc, _ = env.step(env.action_space.sample())
    assert (rew.shape, term.shape, trunc.shape, term.dtype, trunc.dtype) == ((4,), (4,), (4,), bool, bool)


def test_vector_env_equals_gymnasium_sync_vector_env_of_gym_envs():
    n, rng = 4, np.random.default_rng(5)
    ours = RelayVectorEnv(n, MIXED)
    sync = SyncVectorEnv([lambda: RelayGymEnv(MIXED)] * n, autoreset_mode=AutoresetMode.SAME_STEP)
    assert data_equivalence(ours.reset(seed=9), sync.reset(seed=9), exact=True)
    finished = 0
    for _ in range(40):
        a = random_actions(MIXED, rng, n)
        got, want = ours.step(a), sync.step(a)
        for g, w, what in zip(got, want, ("obs", "rewards", "terminations", "truncations", "infos")):
            assert data_equivalence(g, w, exact=True), what
        assert got[0] in ours.observation_space
        finished += int(got[4].get("_final_obs", np.zeros(n, bool)).sum())
    assert finished >= n  # autoresets were compared too


def test_vector_autoreset_gives_a_fresh_episode_and_keeps_the_final_obs():
    env = RelayVectorEnv(2, SHORT, seed=1)
    obs0, _ = env.reset()
    for _ in range(SHORT.max_steps):
        obs, _, term, trunc, infos = env.step(np.zeros((2, SHORT.n_uavs, 3), np.float32))
    assert trunc.all() and not term.any() and infos["_final_obs"].all()
    assert "coverage" not in infos and infos["final_info"]["episode_length"].tolist() == [SHORT.max_steps] * 2
    single = RelayGymEnv(SHORT)
    for w in range(2):
        single.reset(seed=1 + w)
        for _ in range(SHORT.max_steps):
            final, *_ = single.step(np.zeros((SHORT.n_uavs, 3), np.float32))
        np.testing.assert_array_equal(infos["final_obs"][w], final)
        np.testing.assert_array_equal(obs[w], single.reset()[0])  # the world's next episode
        assert not np.array_equal(obs[w], infos["final_obs"][w]) and not np.array_equal(obs[w], obs0[w])


def test_vector_env_takes_torch_or_numpy_actions_and_same_seed_gives_same_results():
    a, b = RelayVectorEnv(3, DRAINING), RelayVectorEnv(3, DRAINING)
    a.reset(seed=[5, 6, 7])
    b.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = random_actions(DRAINING, rng, 3)
        assert data_equivalence(a.step(act), b.step(torch.from_numpy(act).double()), exact=True)


def test_record_episode_statistics_sees_the_episodes_the_env_reports():
    env = RecordEpisodeStatistics(RelayVectorEnv(3, MIXED, seed=2))
    env.reset()
    rng, checked = np.random.default_rng(2), 0
    for _ in range(30):
        *_, infos = env.step(random_actions(MIXED, rng, 3))
        if "episode" in infos:
            done = infos["_episode"]
            np.testing.assert_array_equal(done, infos["_final_info"])
            np.testing.assert_allclose(infos["episode"]["r"][done], infos["final_info"]["episode_return"][done], rtol=1e-5, atol=1e-4)
            np.testing.assert_array_equal(infos["episode"]["l"][done], infos["final_info"]["episode_length"][done])
            checked += int(done.sum())
    assert checked >= 3


def test_make_vec_builds_a_relay_vector_env():
    env = gymnasium.make_vec("tirelay/Relay-v0", num_envs=5, config=MIXED)
    assert isinstance(env, RelayVectorEnv) and env.num_envs == 5 and env.config == MIXED


def test_import_registers_the_env_without_importing_taichi():
    code = ("import sys, gymnasium, tirelay; assert 'tirelay/Relay-v0' in gymnasium.registry; "
            "assert 'taichi' not in sys.modules, 'taichi imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
