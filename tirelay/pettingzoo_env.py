"""PettingZoo interface: `RelayParallelEnv`, one relay world with one agent per UAV.

    env = RelayParallelEnv(RelayConfig(n_uavs=3), seed=0)
    obs, infos = env.reset()
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

`env(...)` gives the AEC version (PettingZoo's `parallel_to_aec`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.interop import (as_actions, episode_metrics, fresh_seed, numpy_views, scalars,
                             state_space, step_metrics, uav_action_space, uav_observation_space)
from tirelay.render.live import DEFAULT_SIZE, RENDER_FPS, LiveView, check_render_mode


class RelayParallelEnv(ParallelEnv):
    """One relay world; agents "uav_0" .. "uav_{N-1}" act simultaneously.

    observation(agent): (obs_dim,) float32 in [-1, 1]; action(agent): (act_dim,) float32
    (a_x, a_y, a_p[, a_z]) in the config's bounds (clipped); reward: the team reward, the same for
    every agent; state(): (state_dim,) float32 in [0, 1].
    A UAV whose battery empties (or that is lost in "destroy" mode) is terminated in that
    step and leaves `agents` for the rest of the episode. The episode ends when no UAV is
    left or at max_steps (every agent truncated); `agents` is then [] and the last
    observations are the final ones. Infos carry this step's per-world metrics (INFO_DOC) as
    Python scalars, and at the end the episode totals (`episode_return`, ...).

    seed: the simulator seed of the first `reset()` that gets none (None: a random one).
    Later `reset()` calls continue with the next episodes; `reset(seed=s)` restarts seed s.
    render_mode "rgb_array": render() returns the world now, RGB (render_size, render_size, 3)
    uint8. "human" is accepted with a warning and renders nothing: there is no window, the
    renderer is off-screen (`tirelay render` writes MP4s).
    """

    metadata: dict[str, Any] = {"name": "tirelay_relay_v0", "render_modes": ["rgb_array"], "render_fps": RENDER_FPS,
                                "is_parallelizable": True}

    def __init__(self, config: RelayConfig | None = None, seed: int | None = None,
                 render_mode: str | None = None, render_size: int = DEFAULT_SIZE) -> None:
        if render_mode == "human":
            import warnings

            warnings.warn("tirelay renders off-screen: render_mode='human' shows nothing; use 'rgb_array' for "
                          "frames or `tirelay render` for an MP4", stacklevel=2)
        else:
            check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self._sim = RelayEnv(config, 1, seed=0)
        self._view = LiveView(self._sim, [0], render_size) if render_mode == "rgb_array" else None
        self.config = cfg = self._sim.config
        self.possible_agents = [f"uav_{i}" for i in range(cfg.n_uavs)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self.observation_spaces = {a: uav_observation_space(cfg) for a in self.possible_agents}
        self.action_spaces = {a: uav_action_space(cfg) for a in self.possible_agents}
        self.state_space = state_space(cfg)
        self._actions = np.zeros((1, cfg.n_uavs, cfg.act_dim), dtype=np.float32)
        self._actions_t = torch.from_numpy(self._actions)  # shares memory with _actions
        self._first_seed = seed
        self._seeded = False  # has the simulator been given a seed by a reset?
        self._ended = False  # did the last step end an episode (the next one already began)?
        self._res = None
        self._v: dict[str, np.ndarray] = {}
        self._state = np.zeros((1, cfg.state_dim), dtype=np.float32)  # view of the current state

    def observation_space(self, agent: str):
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode: ({agent: obs (obs_dim,)}, {agent: {}}) for every UAV."""
        if seed is None and not self._seeded:
            seed = self._first_seed if self._first_seed is not None else fresh_seed(np.random.default_rng())
        if seed is not None:
            obs, state = self._sim.reset(seed=seed)
        elif self._ended:  # the world began its next episode in the step that ended the last
            obs, state = self._res.obs, self._res.state
        else:
            obs, state = self._sim.reset()
        self._seeded, self._ended = True, False
        if self._view is not None:
            self._view.reset(state)
        self._state = state.numpy()
        obs = obs.numpy()
        self.agents = list(self.possible_agents)
        return ({a: obs[0, i].copy() for i, a in enumerate(self.agents)},
                {a: {} for a in self.agents})

    def step(self, actions: dict[str, Any]):
        """Step with {agent: (act_dim,) action}; live agents left out get a zero action.

        Returns dicts over the agents alive before the step: (obs, rewards, terminations,
        truncations, infos)."""
        if not self.agents:
            raise RuntimeError("the episode is over (no agents left): call reset() first")
        self._actions.fill(0.0)
        for agent, action in actions.items():
            i = self._index.get(agent)
            if i is None:
                raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            if agent in self.agents:  # a gone agent's action is ignored (the world ignores it too)
                self._actions[0, i] = as_actions(action, (self.config.act_dim,), f"action of {agent}")
        res = self._sim.step(self._actions_t)
        if self._view is not None:
            self._view.step(res)
        if res is not self._res:  # RelayEnv returns the same buffers every step
            self._res, self._v = res, numpy_views(res)
        v = self._v
        self._ended = bool(v["done"][0])
        metrics = scalars(step_metrics(v), 0)
        if self._ended:
            metrics.update(scalars(episode_metrics(v), 0))
        obs = v["final_obs"] if self._ended else v["obs"]
        self._state = v["final_state"] if self._ended else v["state"]
        reward, truncated = float(v["reward"][0]), bool(v["truncated"][0])
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for agent in self.agents:
            i = self._index[agent]
            observations[agent] = obs[0, i].copy()
            rewards[agent] = reward
            terminations[agent] = bool(v["terminated"][0, i])
            truncations[agent] = truncated
            infos[agent] = dict(metrics)
        self.agents = [] if self._ended else [a for a in self.agents if not terminations[a]]
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state (state_dim,) float32 (at an episode's end: its final state)."""
        return self._state[0].copy()

    def render(self) -> np.ndarray | None:
        """The world now: RGB (render_size, render_size, 3) uint8; None without 'rgb_array'."""
        return None if self._view is None else self._view.images()[0]


def parallel_env(config: RelayConfig | None = None, seed: int | None = None,
                 render_mode: str | None = None, render_size: int = DEFAULT_SIZE) -> RelayParallelEnv:
    """PettingZoo's conventional constructor name for the parallel env."""
    return RelayParallelEnv(config, seed, render_mode, render_size)


def env(config: RelayConfig | None = None, seed: int | None = None, render_mode: str | None = None,
        render_size: int = DEFAULT_SIZE):
    """The AEC version of `RelayParallelEnv` (agents act in turn; the world steps after the last)."""
    return parallel_to_aec(RelayParallelEnv(config, seed, render_mode, render_size))
