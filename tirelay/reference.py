"""ReferenceEnv: the relay world (docs/model.md) in plain NumPy, the model in code.

Slow but readable: a Python loop over worlds, NumPy over links within a world. The Taichi
`RelayEnv` is tested against it value by value, so both follow docs/model-notes.md line by
line: float32 state, float64 arithmetic rounded once on store, counter-based draws.
"""

from __future__ import annotations

import numpy as np
import torch

from tirelay import rng
from tirelay.branching import check_copy, check_source_env
from tirelay.config import RelayConfig
from tirelay.reference_parts import (distance, explore_cell, global_state, inside_any_zone,
                                     link_probs_ug, link_probs_uu, observation, r_comm, r_dist,
                                     r_uav, relay_connectivity, step_energy_mah, uav_altitudes_m,
                                     uav_distances_m)
from tirelay.types import INFO_DOC, TERM_NAMES, StepResult

f32 = np.float32


def _f64(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _accumulate(acc: np.ndarray, value) -> np.ndarray:
    """acc + value, both as float32 values, summed in float64, stored float32."""
    return (_f64(acc) + _f64(np.asarray(value, dtype=f32))).astype(f32)


class ReferenceEnv:
    """W independent relay worlds stepped in NumPy.

    actions: (W, N, A) in the paper's units (a_x, a_y, a_p dBm[, a_z]; A = config.act_dim); obs: (W, N, obs_dim)
    float32; state: (W, state_dim) float32; see tirelay.types for info.
    """

    def __init__(self, config: RelayConfig, num_worlds: int, seed: int | list[int] = 0) -> None:
        if isinstance(num_worlds, bool) or not isinstance(num_worlds, (int, np.integer)):
            raise ValueError(f"num_worlds must be an integer >= 1, got {num_worlds!r}")
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
        self.config = config
        self.num_worlds = int(num_worlds)
        self.seed = seed
        self.obs_dim = config.obs_dim
        self.state_dim = config.state_dim

        w, n, m, k, c = self.num_worlds, config.n_uavs, config.n_ground, config.k_max, config.explore_cells
        self._uav_pos = np.zeros((w, n, 2), f32)
        self._uav_alt = np.zeros((w, n), f32)
        self._battery = np.zeros((w, n), f32)
        self._alive = np.zeros((w, n), bool)
        self._power = np.zeros((w, n), f32)
        self._gp_pos = np.zeros((w, m, 2), f32)
        self._gp_vel = np.zeros((w, m, 2), f32)
        self._gp_speed = np.zeros((w, m), f32)
        self._covered = np.zeros((w, m), bool)
        self._nfz = np.zeros((w, k, 3), f32)
        self._nfz_count = np.zeros(w, np.int32)
        self._explore = np.zeros((w, c, c), np.int32)
        self._t = np.zeros(w, np.int32)
        self._episode = np.zeros(w, np.int32)
        # episode accumulators
        self._ret = np.zeros(w, f32)
        self._terms = np.zeros((w, len(TERM_NAMES)), f32)
        self._cov_sum = np.zeros(w, f32)
        self._conn_sum = np.zeros(w, f32)
        self._energy_sum = np.zeros(w, f32)
        self._nfz_sum = np.zeros(w, f32)
        self._alt_sum = np.zeros(w, f32)
        self._p_los_sum = np.zeros(w, f32)
        self.reset(seed=self.seed)

    # ------------------------------------------------------------------ reset

    def reset(self, seed: int | list[int] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reset every world. With a seed: episodes restart at 0; without: episode += 1.
        A list of S seeds makes S replicas (see `tirelay.rng.world_seeds`).

        Returns obs (W, N, obs_dim) float32 and state (W, state_dim) float32.
        """
        if seed is not None:
            self.seed = seed
            self._world_seed, self._world_id = rng.world_seeds(seed, self.num_worlds)
            self._episode[:] = 0
        else:
            self._episode += 1
        for w in range(self.num_worlds):
            self._reset_world(w)
        obs = np.stack([self._observe(w) for w in range(self.num_worlds)])
        state = np.stack([self._state(w) for w in range(self.num_worlds)])
        self.obs, self.state = torch.from_numpy(obs), torch.from_numpy(state)
        return self.obs, self.state

    def _key(self, w: int, step: int) -> np.ndarray:
        return rng.world_key(int(self._world_seed[w]), int(self._world_id[w]), int(self._episode[w]), step)

    def _reset_world(self, w: int) -> None:
        """Draw world w's new episode (model-notes "Reset of one world"); step field 0."""
        cfg = self.config
        key = self._key(w, 0)

        def u(stream: int, item) -> np.ndarray:
            return rng.uniform(rng.draw_bits(key, stream, item))

        # 1. no-fly zones
        lo, hi = cfg.nfz_range
        k = lo + min(int(np.floor(u(rng.S_NFZ_COUNT, 0)[0] * (hi - lo + 1))), hi - lo)
        zone = np.arange(k)
        self._nfz[w] = 0.0
        self._nfz[w, :k, 0] = u(rng.S_NFZ_X, zone)
        self._nfz[w, :k, 1] = u(rng.S_NFZ_Y, zone)
        self._nfz[w, :k, 2] = cfg.nfz_r_min + u(rng.S_NFZ_R, zone) * (cfg.nfz_r_max - cfg.nfz_r_min)
        self._nfz_count[w] = k
        zones = _f64(self._nfz[w, :k])

        # 2. UAVs: the first spawn candidate outside every zone, else candidate 0
        n, tries = cfg.n_uavs, cfg.spawn_tries
        item = np.arange(n * tries).reshape(n, tries)
        cand = np.stack([u(rng.S_UAV_X, item), u(rng.S_UAV_Y, item)], axis=-1).astype(f32)
        for i in range(n):
            outside = ~inside_any_zone(_f64(cand[i]), zones)
            first = int(np.argmax(outside)) if outside.any() else 0
            self._uav_pos[w, i] = cand[i, first]
        self._uav_alt[w] = cfg.uav_altitude_m

        # 3. GPs: position, speed, heading, velocity
        gp = np.arange(cfg.n_ground)
        self._gp_pos[w, :, 0] = u(rng.S_GP_X, gp)
        self._gp_pos[w, :, 1] = u(rng.S_GP_Y, gp)
        self._gp_speed[w] = u(rng.S_GP_SPEED, gp) * cfg.gp_max_speed
        self._gp_vel[w] = self._velocity(w, rng.TWO_PI * u(rng.S_GP_HEADING, gp))

        # 4. fresh episode
        self._battery[w] = cfg.battery_mah
        self._alive[w] = True
        self._power[w] = self.config.power_min_dbm
        self._t[w] = 0
        self._explore[w] = 0
        self._covered[w] = False
        for acc in (self._ret, self._terms, self._cov_sum, self._conn_sum, self._energy_sum, self._nfz_sum,
                    self._alt_sum, self._p_los_sum):
            acc[w] = 0.0

    def _velocity(self, w: int, heading: np.ndarray) -> np.ndarray:
        """(M, 2) float32 velocity from the stored (float32) speed and a heading."""
        speed = _f64(self._gp_speed[w])
        return np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=-1).astype(f32)

    # ------------------------------------------------------------------- step

    def step(self, actions) -> StepResult:
        """Advance every world one step; done worlds reset in the same step (autoreset)."""
        cfg = self.config
        acts = self._check_actions(actions)
        w_all, n, m = self.num_worlds, cfg.n_uavs, cfg.n_ground
        info = {name: np.zeros(w_all, f32) for name in TERM_NAMES}
        info.update(
            coverage=np.zeros(w_all, f32), connectivity=np.zeros(w_all, f32),
            energy_mah=np.zeros(w_all, f32), live_uavs=np.zeros(w_all, np.int32),
            nfz_violations=np.zeros(w_all, np.int32), alive=np.zeros((w_all, n), bool),
            power_dbm=np.zeros((w_all, n), f32), p_ug=np.zeros((w_all, n, m), f32),
            p_uu=np.zeros((w_all, n, n), f32), link_ug=np.zeros((w_all, n, m), bool),
            p_los=np.zeros(w_all, f32), los_ug=np.zeros((w_all, n, m), bool),
            link_uu=np.zeros((w_all, n, n), bool), covered=np.zeros((w_all, m), bool),
            done=np.zeros(w_all, bool), final_obs=np.zeros((w_all, n, self.obs_dim), f32),
            final_state=np.zeros((w_all, self.state_dim), f32), episode_return=np.zeros(w_all, f32),
            episode_length=np.zeros(w_all, np.int32),
            episode_terms=np.zeros((w_all, len(TERM_NAMES)), f32),
            episode_coverage=np.zeros(w_all, f32), episode_connectivity=np.zeros(w_all, f32),
            episode_energy_mah=np.zeros(w_all, f32), episode_nfz_violations=np.zeros(w_all, f32),
            altitude_m=np.zeros(w_all, f32), episode_altitude_m=np.zeros(w_all, f32),
            episode_p_los=np.zeros(w_all, f32), sinr_db=np.zeros(w_all, f32),
            interference_limited=np.zeros(w_all, f32), limited_ug=np.zeros((w_all, n, m), bool),
            limited_uu=np.zeros((w_all, n, n), bool),
        )
        assert set(info) == set(INFO_DOC)
        obs = np.zeros((w_all, n, self.obs_dim), f32)
        state = np.zeros((w_all, self.state_dim), f32)
        reward = np.zeros(w_all, f32)
        terminated = np.zeros((w_all, n), bool)
        truncated = np.zeros(w_all, bool)

        for w in range(w_all):
            reward[w], truncated[w], done = self._step_world(w, acts[w], info)
            terminated[w] = ~self._alive[w]
            obs[w], state[w] = self._observe(w), self._state(w)
            if done:
                self._finish_episode(w, obs[w], state[w], info)
                self._episode[w] += 1
                self._reset_world(w)
                obs[w], state[w] = self._observe(w), self._state(w)

        self.obs, self.state = torch.from_numpy(obs), torch.from_numpy(state)
        return StepResult(
            obs=self.obs, state=self.state, reward=torch.from_numpy(reward),
            terminated=torch.from_numpy(terminated), truncated=torch.from_numpy(truncated),
            info={name: torch.from_numpy(value) for name, value in info.items()})

    def _check_actions(self, actions) -> np.ndarray:
        """(W, N, A) float64 actions; raises ValueError on a wrong shape or a non-finite value."""
        if isinstance(actions, torch.Tensor):
            acts = actions.detach().cpu().to(torch.float64).numpy()
        else:
            acts = np.asarray(actions, dtype=np.float64)
        expected = (self.num_worlds, self.config.n_uavs, self.config.act_dim)
        if acts.shape != expected:
            raise ValueError(f"actions must have shape (W, N, A) = {expected}, got {tuple(acts.shape)}")
        if self.config.check_actions:
            bad = np.argwhere(~np.isfinite(acts).all(axis=-1))
            if len(bad):
                w, i = (int(v) for v in bad[0])
                values = ", ".join(repr(float(v)) for v in acts[w, i])
                raise ValueError(f"actions[{w}, {i}] is not finite: [{values}] (world {w}, agent uav_{i})")
        return acts

    def _step_world(self, w: int, action: np.ndarray, info: dict) -> tuple[float, bool, bool]:
        """World w from t to t + 1 (model-notes "One step", items 1-8 and 10).

        Writes this step's info row; returns (reward, truncated, done).
        """
        cfg = self.config
        key = self._key(w, int(self._t[w]) + 1)
        alive0 = self._alive[w].copy()
        zones = _f64(self._nfz[w, : self._nfz_count[w]])

        # 1. UAVs move (dead ones stay, silent)
        low, high = np.array(cfg.action_low), np.array(cfg.action_high)
        a = np.clip(action, low, high)
        p_old = self._uav_pos[w].copy()
        q = np.clip(_f64(p_old) + cfg.uav_speed_scale * a[:, :2], 0.0, 1.0).astype(f32)
        if cfg.nfz_mode == "block":
            blocked = inside_any_zone(_f64(q), zones)
            q[blocked] = p_old[blocked]
        q[~alive0] = p_old[~alive0]
        self._uav_pos[w] = q
        self._power[w] = np.where(alive0, a[:, 2], 0.0).astype(f32)
        moved = distance(_f64(q[:, 0]) - _f64(p_old[:, 0]), _f64(q[:, 1]) - _f64(p_old[:, 1]))
        climbed = np.zeros(cfg.n_uavs)
        if cfg.altitude_control:  # the climb goes with the move (a blocked move keeps its altitude too)
            h_old = self._uav_alt[w].copy()
            h = np.clip(_f64(h_old) + cfg.climb_max_m * a[:, 3], cfg.alt_min_m, cfg.alt_max_m).astype(f32)
            if cfg.nfz_mode == "block":
                h[blocked] = h_old[blocked]
            h[~alive0] = h_old[~alive0]
            self._uav_alt[w] = h
            climbed = np.maximum(_f64(h) - _f64(h_old), 0.0)

        # 2. energy and batteries
        power = _f64(self._power[w])
        energy = np.where(alive0, step_energy_mah(cfg, moved, climbed, power), 0.0)
        battery = np.maximum(_f64(self._battery[w]) - energy, 0.0)
        self._battery[w] = battery.astype(f32)

        # 3. GPs move: turn draw first, then reflect off the edges
        gp = np.arange(cfg.n_ground)
        turn = rng.uniform(rng.draw_bits(key, rng.S_GP_TURN, gp)) < cfg.gp_turn_prob
        heading = rng.TWO_PI * rng.uniform(rng.draw_bits(key, rng.S_GP_TURN_HEADING, gp))
        vel = np.where(turn[:, None], self._velocity(w, heading), self._gp_vel[w])
        pos = _f64(self._gp_pos[w]) + _f64(vel)
        below, above = pos < 0.0, pos > 1.0
        pos = np.where(below, -pos, np.where(above, 2.0 - pos, pos))
        vel = np.where(below | above, -vel, vel)
        self._gp_pos[w], self._gp_vel[w] = pos.astype(f32), vel.astype(f32)

        # 4. NFZ test; destroy mode removes a UAV before links
        uav_xy, gp_xy = _f64(self._uav_pos[w]), _f64(self._gp_pos[w])
        inside = alive0 & inside_any_zone(uav_xy, zones)
        lost = inside if cfg.nfz_mode == "destroy" else np.zeros_like(inside)
        active = alive0 & ~lost

        # 5-6. links, coverage, relay connectivity
        alt_m = uav_altitudes_m(cfg, _f64(self._uav_alt[w]))
        ground = link_probs_ug(cfg, key, uav_xy, alt_m, power, active, gp_xy)
        p_ug, los_ug, p_los = ground.p, ground.los, ground.p_los
        d_uu = uav_distances_m(cfg, uav_xy, alt_m)
        air = link_probs_uu(cfg, key, d_uu, power, active)
        p_uu = air.p
        link_ug, link_uu = p_ug >= cfg.link_threshold, p_uu >= cfg.link_threshold
        covered = link_ug.any(axis=0)
        coverage = covered.mean()
        connectivity = relay_connectivity(link_ug, link_uu)
        self._covered[w] = covered

        # 7. reward terms (TERM_NAMES order)
        n_alive0 = max(int(alive0.sum()), 1)
        t_dist = r_dist(cfg, uav_xy, active, gp_xy)
        t_comm = r_comm(p_ug, active)
        t_explore = self._explore_reward(w, uav_xy, active)
        t_energy = energy.sum() / cfg.n_uavs / cfg.energy_budget_mah
        t_nfz = inside.sum() / n_alive0
        t_hover = (alive0 & (moved < cfg.hover_eps)).sum() / n_alive0
        t_uav = r_uav(cfg, d_uu, active, p_uu)
        reward = float(cfg.w_dist * t_dist + cfg.w_comm * t_comm + cfg.w_explore * t_explore
                       - cfg.w_energy * t_energy - cfg.w_nfz * t_nfz - cfg.w_hover * t_hover
                       + cfg.w_uav * t_uav)
        terms = np.array([t_dist, t_comm, t_explore, t_energy, t_nfz, t_hover, t_uav])

        # 8. termination and truncation
        self._alive[w] = active & (battery > 0.0)
        self._t[w] += 1
        any_alive = bool(self._alive[w].any())
        truncated = bool(self._t[w] == cfg.max_steps and any_alive)
        done = (not any_alive) or truncated

        # 10. episode accumulators (float32 values summed in float64)
        self._ret[w] = _accumulate(self._ret[w], reward)
        self._terms[w] = _accumulate(self._terms[w], terms)
        self._cov_sum[w] = _accumulate(self._cov_sum[w], coverage)
        self._conn_sum[w] = _accumulate(self._conn_sum[w], connectivity)
        self._energy_sum[w] = _accumulate(self._energy_sum[w], energy.sum())
        self._nfz_sum[w] = _accumulate(self._nfz_sum[w], inside.sum())
        altitude = alt_m[active].sum() / active.sum() if active.any() else 0.0
        n_links = active.sum() * cfg.n_ground  # UAV-GP links of the active UAVs
        p_los_mean = p_los.sum() / n_links if active.any() else 0.0
        sinr_mean = ground.sinr_db.sum() / n_links if active.any() else 0.0
        limited = ground.limited.sum() / n_links if active.any() else 0.0
        self._alt_sum[w] = _accumulate(self._alt_sum[w], altitude)
        self._p_los_sum[w] = _accumulate(self._p_los_sum[w], p_los_mean)

        for name, value in zip(TERM_NAMES, terms):
            info[name][w] = value
        info["coverage"][w], info["connectivity"][w] = coverage, connectivity
        info["energy_mah"][w] = energy.sum()
        info["live_uavs"][w] = self._alive[w].sum()
        info["nfz_violations"][w] = inside.sum()
        info["alive"][w], info["power_dbm"][w] = self._alive[w], self._power[w]
        info["p_ug"][w], info["p_uu"][w] = p_ug, p_uu
        info["link_ug"][w], info["link_uu"][w], info["covered"][w] = link_ug, link_uu, covered
        info["los_ug"][w], info["p_los"][w], info["altitude_m"][w] = los_ug, p_los_mean, altitude
        info["sinr_db"][w], info["interference_limited"][w] = sinr_mean, limited
        info["limited_ug"][w], info["limited_uu"][w] = ground.limited, air.limited
        info["done"][w] = done
        return reward, truncated, done

    def _explore_reward(self, w: int, uav_xy: np.ndarray, active: np.ndarray) -> float:
        """All active UAVs visit their cells first; then each earns 1/sqrt(count). Sum / N."""
        row, col = explore_cell(uav_xy[active], self.config.explore_cells)
        np.add.at(self._explore[w], (row, col), 1)
        count = _f64(self._explore[w][row, col])
        return float((1.0 / np.sqrt(count)).sum() / self.config.n_uavs)

    def _finish_episode(self, w: int, obs: np.ndarray, state: np.ndarray, info: dict) -> None:
        """Copy world w's last observation and episode totals into info (before its reset)."""
        length = int(self._t[w])
        info["final_obs"][w], info["final_state"][w] = obs, state
        info["episode_return"][w] = self._ret[w]
        info["episode_length"][w] = length
        info["episode_terms"][w] = self._terms[w]
        info["episode_coverage"][w] = _f64(self._cov_sum[w]) / length
        info["episode_connectivity"][w] = _f64(self._conn_sum[w]) / length
        info["episode_energy_mah"][w] = self._energy_sum[w]
        info["episode_nfz_violations"][w] = self._nfz_sum[w]
        info["episode_altitude_m"][w] = _f64(self._alt_sum[w]) / length
        info["episode_p_los"][w] = _f64(self._p_los_sum[w]) / length

    # ------------------------------------------------------------ branching

    # every per-world array of the state (the episode accumulators included)
    _WORLD_ARRAYS = ("_uav_pos", "_uav_alt", "_battery", "_alive", "_power", "_gp_pos", "_gp_vel", "_gp_speed",
                     "_covered", "_nfz", "_nfz_count", "_explore", "_t", "_episode", "_ret", "_terms", "_cov_sum",
                     "_conn_sum", "_energy_sum", "_nfz_sum", "_alt_sum", "_p_los_sum")

    def copy_worlds(self, src, dst, from_env: "ReferenceEnv | None" = None, same_randomness: bool = False) -> None:
        """`RelayEnv.copy_worlds`: world `dst[j]` takes the full state of world `src[j]` of
        `from_env` (default this env); with `same_randomness` also its (seed, world id)."""
        source = self if from_env is None else from_env
        if from_env is not None:
            check_source_env(self, from_env)
        s, d = check_copy(src, dst, source.num_worlds, self.num_worlds)
        names = self._WORLD_ARRAYS + (("_world_seed", "_world_id") if same_randomness else ())
        for name in names:
            getattr(self, name)[d] = getattr(source, name)[s]  # fancy indexing reads a copy first
        self.obs, self.state = self.obs.clone(), self.state.clone()
        self.obs[d], self.state[d] = source.obs[s], source.state[s]

    # --------------------------------------------------- observation, state

    def _observe(self, w: int) -> np.ndarray:
        """(N, obs_dim) float32 observations of world w's current state."""
        args = (_f64(self._uav_pos[w]), _f64(self._uav_alt[w]), _f64(self._battery[w]), _f64(self._power[w]), self._alive[w],
                int(self._t[w]), _f64(self._gp_pos[w]), self._covered[w],
                _f64(self._nfz[w, : self._nfz_count[w]]))
        return np.stack([observation(self.config, i, *args) for i in range(self.config.n_uavs)])

    def _state(self, w: int) -> np.ndarray:
        """(state_dim,) float32 global state of world w."""
        return global_state(self.config, _f64(self._uav_pos[w]), _f64(self._uav_alt[w]), _f64(self._battery[w]), self._alive[w],
                            int(self._t[w]), _f64(self._gp_pos[w]), self._covered[w],
                            _f64(self._nfz[w]), int(self._nfz_count[w]), _f64(self._power[w]))

    # ------------------------------------------------------------ properties

    @property
    def uav_pos(self) -> torch.Tensor:
        """(W, N, 2) float32."""
        return torch.from_numpy(self._uav_pos.copy())

    @property
    def uav_alt(self) -> torch.Tensor:
        """(W, N) float32 altitudes in metres (uav_altitude_m unless altitude_mode='action')."""
        return torch.from_numpy(self._uav_alt.copy())

    @property
    def battery_mah(self) -> torch.Tensor:
        """(W, N) float32."""
        return torch.from_numpy(self._battery.copy())

    @property
    def alive(self) -> torch.Tensor:
        """(W, N) bool."""
        return torch.from_numpy(self._alive.copy())

    @property
    def power_dbm(self) -> torch.Tensor:
        """(W, N) float32, the power used in the last step (0 after reset)."""
        return torch.from_numpy(self._power.copy())

    @property
    def gp_pos(self) -> torch.Tensor:
        """(W, M, 2) float32."""
        return torch.from_numpy(self._gp_pos.copy())

    @property
    def gp_vel(self) -> torch.Tensor:
        """(W, M, 2) float32, map units per step."""
        return torch.from_numpy(self._gp_vel.copy())

    @property
    def gp_speed(self) -> torch.Tensor:
        """(W, M) float32."""
        return torch.from_numpy(self._gp_speed.copy())

    @property
    def nfz(self) -> torch.Tensor:
        """(W, K_max, 3) float32 (cx, cy, r); zero rows for absent zones."""
        return torch.from_numpy(self._nfz.copy())

    @property
    def nfz_count(self) -> torch.Tensor:
        """(W,) int32."""
        return torch.from_numpy(self._nfz_count.copy())

    @property
    def explore(self) -> torch.Tensor:
        """(W, C, C) int32 visit counts, explore[w, cx, cy]."""
        return torch.from_numpy(self._explore.copy())

    @property
    def t(self) -> torch.Tensor:
        """(W,) int32 steps taken in the current episode."""
        return torch.from_numpy(self._t.copy())

    @property
    def episode(self) -> torch.Tensor:
        """(W,) int32 episode counter."""
        return torch.from_numpy(self._episode.copy())
