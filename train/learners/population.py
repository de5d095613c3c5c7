"""What every learner here shares: S replicas trained together on one batched env, and the
bookkeeping of the episodes that finish during an iteration (MAPPO's `learner.py`, the
off-policy learners' `offpolicy.py` derive from `PopulationLearner`).

A subclass sets, before using these methods: `env` (a RelayEnv of S x Wr worlds), `tc`
(its TrainConfig), `S`, `T` (steps per iteration), `Wr` (worlds per replica) and
`iteration`; it calls `_episode_buffers()` once and `_record_episodes(t)` after step t
(MAPPO's lane processes: each lane's env holds a slice of the worlds, `_record_episodes(t, worlds)`).
"""

from __future__ import annotations

import math

import torch

from tirelay.types import TERM_NAMES

# per-replica metrics of one iteration (metrics.csv columns after the bookkeeping ones)
EPISODE_COLUMNS = ("episodes", "return_mean", "return_std", *TERM_NAMES, "coverage", "connectivity",
                   "energy_mah", "nfz_violations", "live_uavs")

# episode records kept per step (name in PopulationLearner.ep, key of env.info)
EPISODE_INFO = (("return", "episode_return"), ("length", "episode_length"), ("coverage", "episode_coverage"),
                ("connectivity", "episode_connectivity"), ("energy_mah", "episode_energy_mah"),
                ("nfz_violations", "episode_nfz_violations"), ("live_uavs", "live_uavs"))


class PopulationLearner:
    """Episode records and per-replica metrics of S replicas (see the module docstring)."""

    S: int
    T: int
    Wr: int
    iteration: int
    updated = True  # the last iteration ran gradient updates, so its losses are numbers (train/divergence.py)

    def watched(self) -> dict[str, list[torch.Tensor]]:
        """{network: its parameters} that must stay finite (train/divergence.py checks them once per
        iteration); leading dim of each: the members, S x members per replica."""
        raise NotImplementedError

    def _episode_buffers(self) -> None:
        """(S, T, Wr) records of the episodes that finish at each step of an iteration."""
        S, T, Wr = self.S, self.T, self.Wr
        self.done = torch.zeros(S, T, Wr, dtype=torch.bool)
        self.ep = {k: torch.zeros(S, T, Wr, dtype=torch.float32) for k, _ in EPISODE_INFO}
        self.ep_terms = torch.zeros(S, T, Wr, len(TERM_NAMES), dtype=torch.float32)

    def _record_episodes(self, t: int, worlds: tuple[int, int] | None = None) -> None:
        """Step t's finished episodes (env.info after the step) into the episode buffers; `worlds`
        (j0, j1): the env holds worlds j0..j1-1 of each replica (a lane's slice), else all Wr."""
        info, S = self.env.info, self.S
        j0, j1 = (0, self.Wr) if worlds is None else worlds
        Wk = j1 - j0
        self.done[:, t, j0:j1] = info["done"].view(S, Wk)
        if not bool(info["done"].any()):  # most steps: nothing to record (unfinished slots are masked out)
            return
        for key, name in EPISODE_INFO:
            self.ep[key][:, t, j0:j1] = info[name].view(S, Wk)
        self.ep_terms[:, t, j0:j1] = info["episode_terms"].view(S, Wk, -1)

    def close(self) -> None:
        """Stop any worker processes (MAPPO's lane processes); the learner can still be read."""

    def worker_cpu_seconds(self) -> float:
        """CPU seconds used by worker processes so far (0 without them)."""
        return 0.0

    def _lr_frac(self) -> float:
        return max(0.0, 1.0 - self.iteration / self.tc.iterations) if self.tc.anneal_lr else 1.0

    def _per_replica(self, x: torch.Tensor) -> torch.Tensor:
        """(S x k,) member values -> (S,) means."""
        return x.view(self.S, -1).mean(1)

    def episode_metrics(self) -> dict[str, torch.Tensor]:
        """(S,) metrics of the episodes that finished in the last rollout (NaN where none)."""
        done = self.done.float().flatten(1)
        n = done.sum(1)
        cnt = n.clamp_min(1.0)
        nan = torch.full_like(n, math.nan)

        def mean(x: torch.Tensor) -> torch.Tensor:
            return torch.where(n > 0, (x.flatten(1) * done).sum(1) / cnt, nan)

        out = {"episodes": n}
        r = mean(self.ep["return"])
        out["return_mean"] = r
        var = ((self.ep["return"].flatten(1) - r[:, None]) ** 2 * done).sum(1) / (cnt - 1).clamp_min(1.0)
        out["return_std"] = torch.where(n > 1, var.sqrt(), nan)
        per_step = self.ep_terms / self.ep["length"].clamp_min(1.0)[..., None]
        for k, name in enumerate(TERM_NAMES):
            out[name] = mean(per_step[..., k])
        for name in ("coverage", "connectivity", "energy_mah", "nfz_violations", "live_uavs"):
            out[name] = mean(self.ep[name])  # episode means (coverage, connectivity), totals, final count
        return out
