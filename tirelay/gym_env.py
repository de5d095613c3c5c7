"""Gymnasium interfaces: `RelayGymEnv` (one world, joint action) and `RelayVectorEnv` (a batch).

Both are registered as "tirelay/Relay-v0" on `import tirelay`:
`gymnasium.make("tirelay/Relay-v0", config=...)` and
`gymnasium.make_vec("tirelay/Relay-v0", num_envs=64, config=...)` (a `RelayVectorEnv`).

Episode numbering: `reset(seed=s)` starts episode 0 of seed s; each later `reset()` starts the
next episode of the same world. When an episode ends inside `step`, the world has already
begun the next one (RelayEnv's same-step autoreset) and the following `reset()` returns that
episode's first observation, so episode k here is episode k of `RelayEnv(config, 1, seed=s)`
and world i of `RelayVectorEnv.reset(seed=s)` is `RelayGymEnv.reset(seed=s + i)`, exactly as
Gymnasium's `SyncVectorEnv` (same-step autoreset) would batch it.

Rendering: `render_mode="rgb_array"` (both; `gymnasium.make(..., render_mode="rgb_array_list")`
adds Gymnasium's RenderCollection) draws the world with the off-screen renderer
(tirelay.render.live): `render()` returns an RGB (render_size, render_size, 3) uint8 image,
the vector env a tuple of them, one per world (or per world of `render_worlds`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.interop import (as_actions, episode_metrics, fresh_seed, numpy_views, scalars,
                             step_metrics, uav_action_space, uav_observation_space)
from tirelay.render.live import DEFAULT_SIZE, RENDER_FPS, LiveView, check_render_mode


def joint_observation_space(config: RelayConfig) -> gym.spaces.Box:
    """All UAVs' observations: Box(-1, 1, (N, obs_dim), float32)."""
    return batch_space(uav_observation_space(config), config.n_uavs)


def joint_action_space(config: RelayConfig) -> gym.spaces.Box:
    """All UAVs' actions: Box (N, act_dim) float32, row i = (a_x, a_y, a_p[, a_z]) of UAV i."""
    return batch_space(uav_action_space(config), config.n_uavs)


class RelayGymEnv(gym.Env):
    """One relay world as a Gymnasium env with a joint action.

    observation: (N, obs_dim) float32 in [-1, 1] (a dead UAV's row is zeros);
    action: (N, A) float32, (a_x, a_y, a_p) per UAV in the config's bounds (clipped), and a_z with
    altitude_mode="action" (A = config.act_dim);
    reward: the team reward (float); terminated: every UAV is dead; truncated: max_steps.
    info: this step's metrics (INFO_DOC, Python scalars); at an episode's end also its
    totals (`episode_return`, `episode_length`, `episode_<term>`, `episode_coverage`, ...).
    At an episode's end the observation is the final one. render(): the world now, RGB
    (render_size, render_size, 3) uint8 (after an episode's last step: its final state).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(self, config: RelayConfig | None = None, render_mode: str | None = None,
                 render_size: int = DEFAULT_SIZE) -> None:
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self._sim = RelayEnv(config, 1, seed=0)
        self._view = LiveView(self._sim, [0], render_size) if render_mode else None
        self.config = cfg = self._sim.config
        self.observation_space = joint_observation_space(cfg)
        self.action_space = joint_action_space(cfg)
        self._actions = np.zeros((1, *self.action_space.shape), dtype=np.float32)
        self._actions_t = torch.from_numpy(self._actions)  # shares memory with _actions
        self._res = None
        self._v: dict[str, np.ndarray] = {}
        self._seeded = False  # has the simulator been given a seed by a reset?
        self._ended = False  # did the last step end an episode (the next one already began)?

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode: (obs (N, obs_dim) float32, {})."""
        super().reset(seed=seed)
        if seed is not None:
            obs, state = self._sim.reset(seed=seed)
        elif not self._seeded:
            obs, state = self._sim.reset(seed=fresh_seed(self.np_random))
        elif self._ended:
            obs, state = self._res.obs, self._res.state  # the step that ended the last episode began this one
        else:
            obs, state = self._sim.reset()
        self._seeded, self._ended = True, False
        if self._view is not None:
            self._view.reset(state)
        return obs[0].numpy().copy(), {}

    def step(self, action):
        """One step with `action` (N, A): (obs, reward, terminated, truncated, info)."""
        self._actions[0] = as_actions(action, self._actions.shape[1:])
        res = self._sim.step(self._actions_t)
        if self._view is not None:
            self._view.step(res)
        v = self._views(res)
        info = scalars(step_metrics(v), 0)
        self._ended = bool(v["done"][0])
        if self._ended:
            info.update(scalars(episode_metrics(v), 0))
            obs = v["final_obs"][0].copy()
        else:
            obs = v["obs"][0].copy()
        terminated = bool(v["terminated"][0].all())
        return obs, float(v["reward"][0]), terminated, bool(v["truncated"][0]), info

    def render(self) -> np.ndarray | None:
        """The world now: RGB (render_size, render_size, 3) uint8; None without a render_mode."""
        if self._view is None:
            gym.logger.warn("render() was called without a render_mode: make the env with render_mode='rgb_array'")
            return None
        return self._view.images()[0]

    def _views(self, res) -> dict[str, np.ndarray]:
        if res is not self._res:  # RelayEnv returns the same buffers every step
            self._res, self._v = res, numpy_views(res)
        return self._v


class RelayVectorEnv(VectorEnv):
    """`num_envs` relay worlds stepped together (one RelayEnv), same-step autoreset.

    reset(seed=s) seeds world i with s + i (or takes a list of num_envs seeds), so world i
    replays `RelayGymEnv.reset(seed=s + i)`. step(actions (num_envs, N, A), NumPy or torch)
    returns NumPy arrays: obs (num_envs, N, obs_dim) float32, rewards (num_envs,) float64,
    terminations (num_envs,) bool (every UAV dead), truncations (num_envs,) bool, infos.
    infos follow Gymnasium's same-step convention: per-world metric arrays with `_key` masks
    (False for worlds that just finished), and for those worlds `final_obs` (object array of
    (N, obs_dim) arrays) and `final_info` (the finished step's metrics and the episode totals).
    render(): a tuple of RGB images, one per world of `render_worlds` (default: every world;
    each costs a few ms per rendered step).
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"],
                                "render_fps": RENDER_FPS}

    def __init__(self, num_envs: int, config: RelayConfig | None = None, seed: int | None = None,
                 render_mode: str | None = None, render_worlds: list[int] | None = None,
                 render_size: int = DEFAULT_SIZE) -> None:
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self._sim = RelayEnv(config, num_envs, seed=0)
        self.config = cfg = self._sim.config
        self.num_envs = self._sim.num_worlds
        worlds = list(range(self.num_envs)) if render_worlds is None else list(render_worlds)
        self._view = LiveView(self._sim, worlds, render_size) if render_mode else None
        self.single_observation_space = joint_observation_space(cfg)
        self.single_action_space = joint_action_space(cfg)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._first_seed = seed  # used by the first reset() that gets no seed
        self._seeded = False
        self._res = None
        self._v: dict[str, np.ndarray] = {}

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Reset every world: (obs (num_envs, N, obs_dim) float32, {})."""
        if options and "reset_mask" in options:
            raise ValueError("RelayVectorEnv resets all worlds together; reset_mask is not supported "
                             "(worlds reset themselves in the step that ends them)")
        if seed is None and not self._seeded:
            seed = self._first_seed
            if seed is None:
                super().reset(seed=None)
                seed = fresh_seed(self.np_random)
        if seed is None:
            obs, state = self._sim.reset()
        else:
            seeds = self._world_seeds(seed)
            super().reset(seed=seeds[0])
            obs, state = self._sim.reset(seed=seeds)
        self._seeded = True
        if self._view is not None:
            self._view.reset(state)
        return obs.numpy().copy(), {}

    def _world_seeds(self, seed: int | list[int]) -> list[int]:
        n = self.num_envs
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(n)]
        seeds = [int(s) for s in seed]
        if len(seeds) != n:
            raise ValueError(f"reset(seed=...) takes an int or a list of num_envs={n} ints, got {len(seeds)} seeds")
        return seeds

    def step(self, actions):
        """Step every world with `actions` (num_envs, N, A): (obs, rewards, terminations, truncations, infos)."""
        if not isinstance(actions, torch.Tensor):
            actions = torch.from_numpy(as_actions(actions, self.action_space.shape, "actions"))
        res = self._sim.step(actions)
        if self._view is not None:
            self._view.step(res)
        v = self._views(res)
        done = v["done"].copy()
        infos: dict[str, Any] = {}
        live = ~done
        if live.any():
            for k, a in step_metrics(v).items():
                infos[k], infos[f"_{k}"] = np.where(live, a, a.dtype.type(0)), live.copy()
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for w in np.flatnonzero(done):
                final_obs[w] = v["final_obs"][w].copy()
            final_info: dict[str, Any] = {}
            for k, a in {**step_metrics(v), **episode_metrics(v)}.items():
                final_info[k], final_info[f"_{k}"] = np.where(done, a, a.dtype.type(0)), done.copy()
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
        return (v["obs"].copy(), v["reward"].astype(np.float64), v["terminated"].all(axis=1),
                v["truncated"].copy(), infos)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """The worlds now: a tuple of RGB (render_size, render_size, 3) uint8 images, one per
        rendered world; None without a render_mode."""
        if self._view is None:
            gym.logger.warn("render() was called without a render_mode: make the env with render_mode='rgb_array'")
            return None
        return tuple(self._view.images())

    def _views(self, res) -> dict[str, np.ndarray]:
        if res is not self._res:
            self._res, self._v = res, numpy_views(res)
        return self._v
