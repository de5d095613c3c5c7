"""Record, for a chosen few worlds, everything a renderer needs per step."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from tirelay.spec import state_segments
from tirelay.types import StepResult

FRAME_KEYS = ("t", "uav_pos", "uav_alt", "alive", "battery_frac", "power_dbm", "gp_pos", "covered", "p_ug",
              "p_uu", "link_ug", "link_uu", "los_ug", "limited_ug", "limited_uu", "nfz", "nfz_count", "explore",
              "reward", "coverage", "connectivity", "energy_mah", "done")


class Recorder:
    """Captures frames of `worlds` from an env (RelayEnv or ReferenceEnv).

    Call `capture(state)` with the state `reset()` returned, and `capture(result)` with
    each `step()`'s result. A frame
    shows the world after the step; for a world that finished in that step it shows the
    episode's last state (taken from `final_state`), not the new episode's first.
    `frames[k][name]` is a numpy array with a leading (len(worlds),) axis; `uav_alt` is in
    metres (uav_altitude_m throughout at fixed altitude), `los_ug` the step's LoS flags and
    `limited_ug`, `limited_uu` its interference-limited links (all False in the reset frame,
    which has no links).
    """

    def __init__(self, env, worlds: list[int] | None = None) -> None:
        W = env.num_worlds
        self.worlds = list(range(min(4, W))) if worlds is None else [int(w) for w in worlds]
        bad = [w for w in self.worlds if not 0 <= w < W]
        if bad or not self.worlds:
            raise ValueError(f"worlds to record must be in [0, {W}), got {worlds}")
        self.env = env
        self.config = env.config
        self.frames: list[dict[str, np.ndarray]] = []
        self._idx = torch.tensor(self.worlds)

    def _pick(self, x: torch.Tensor) -> np.ndarray:
        return x.index_select(0, self._idx.to(x.device)).cpu().numpy().copy()

    def capture(self, result) -> None:
        env, c = self.env, self.config
        N, M = c.n_uavs, c.n_ground
        is_step = isinstance(result, StepResult)
        state = self._pick(result.state if is_step else result)
        frame: dict[str, np.ndarray] = {}
        if is_step:
            info = result.info
            done = self._pick(info["done"])
            final = self._pick(info["final_state"])
            state = np.where(done[:, None], final, state)
            frame.update(reward=self._pick(result.reward), coverage=self._pick(info["coverage"]),
                         connectivity=self._pick(info["connectivity"]), energy_mah=self._pick(info["energy_mah"]),
                         power_dbm=self._pick(info["power_dbm"]), covered=self._pick(info["covered"]),
                         p_ug=self._pick(info["p_ug"]), p_uu=self._pick(info["p_uu"]),
                         link_ug=self._pick(info["link_ug"]), link_uu=self._pick(info["link_uu"]),
                         los_ug=self._pick(info["los_ug"]), limited_ug=self._pick(info["limited_ug"]),
                         limited_uu=self._pick(info["limited_uu"]), done=done)
        else:
            n = len(self.worlds)
            frame.update(reward=np.zeros(n, np.float32), coverage=np.zeros(n, np.float32),
                         connectivity=np.zeros(n, np.float32), energy_mah=np.zeros(n, np.float32),
                         power_dbm=self._pick(env.power_dbm), covered=np.zeros((n, M), bool),
                         p_ug=np.zeros((n, N, M), np.float32), p_uu=np.zeros((n, N, N), np.float32),
                         link_ug=np.zeros((n, N, M), bool), link_uu=np.zeros((n, N, N), bool),
                         los_ug=np.zeros((n, N, M), bool), limited_ug=np.zeros((n, N, M), bool),
                         limited_uu=np.zeros((n, N, N), bool), done=np.zeros(n, bool))
        frame.update(self._unpack_state(state))
        frame["explore"] = self._pick(env.explore)
        if is_step and self.frames:
            self._final_explore(frame, self.frames[-1])
        self.frames.append(frame)

    def _unpack_state(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The frame's parts of the global state (V, state_dim), read by its named segments
        (tirelay.spec) rather than by offsets of our own; its covered flags come from info."""
        c, segments = self.config, state_segments(self.config)

        def part(name: str) -> np.ndarray:  # (V, count, width)
            s = segments[name]
            return state[:, s.slice].reshape(len(state), s.count, s.width)

        if c.altitude_control:  # the state holds (h - alt_min) / (alt_max - alt_min)
            alt = c.alt_min_m + part("uav_alt")[..., 0].astype(np.float64) * (c.alt_max_m - c.alt_min_m)
        else:
            alt = np.full((len(state), c.n_uavs), c.uav_altitude_m)
        return {"uav_pos": part("uav_pos"), "uav_alt": alt.astype(np.float32), "gp_pos": part("gp_pos"),
                "nfz": part("nfz"), "battery_frac": part("battery")[..., 0], "alive": part("alive")[..., 0] > 0.5,
                "nfz_count": (part("nfz_present")[..., 0] > 0.5).sum(1).astype(np.int32),
                "t": np.rint(part("time")[:, 0, 0] * c.max_steps).astype(np.int32)}

    def _final_explore(self, frame: dict, prev: dict) -> None:
        """A finished world's grid is already cleared by autoreset; rebuild its last one:
        the previous frame's grid plus this step's visits (every UAV still flying after the
        move, as in r_explore: alive before the step and not lost to a zone)."""
        C = self.config.explore_cells
        for v in np.nonzero(frame["done"])[0]:
            fresh = prev["done"][v]  # a one-step episode: it started from a cleared grid
            grid = np.zeros_like(prev["explore"][v]) if fresh else prev["explore"][v].copy()
            pos = frame["uav_pos"][v].astype(np.float64)
            active = np.ones_like(prev["alive"][v]) if fresh else prev["alive"][v].copy()
            if self.config.nfz_mode == "destroy":
                zones = frame["nfz"][v, : frame["nfz_count"][v]].astype(np.float64)
                d = np.sqrt(((pos[:, None, :] - zones[None, :, :2]) ** 2).sum(-1))
                active &= ~(d < zones[None, :, 2]).any(1)
            cells = np.minimum(np.floor(pos * C).astype(int), C - 1)
            for i in np.nonzero(active)[0]:
                grid[cells[i, 0], cells[i, 1]] += 1
            frame["explore"][v] = grid

    def arrays(self) -> dict[str, np.ndarray]:
        """All frames stacked: name -> (T, len(worlds), ...)."""
        return {k: np.stack([f[k] for f in self.frames]) for k in FRAME_KEYS}

    def save(self, path: str | Path) -> None:
        """Write an .npz (atomically) with the frames and the config TOML."""
        from tirelay.io import atomic_write_bytes

        buf = io.BytesIO()
        np.savez_compressed(buf, worlds=np.array(self.worlds), config_toml=np.array(self.config.to_toml()),
                            **self.arrays())
        atomic_write_bytes(Path(path), buf.getvalue())
