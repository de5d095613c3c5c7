"""Run a policy on a batched env and summarise the finished episodes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from tirelay.types import TERM_NAMES

EPISODE_METRICS = ("return", "length", *TERM_NAMES, "coverage", "connectivity", "energy_mah",
                   "nfz_violations", "altitude_m", "p_los")


@dataclass
class EpisodeStats:
    """Per-episode metrics of every finished episode, one tensor (E,) per metric."""

    values: dict[str, torch.Tensor]

    @property
    def episodes(self) -> int:
        return int(self.values["return"].numel())

    def summary(self) -> dict[str, dict[str, float]]:
        """mean, std and a normal-approximation 95% CI half-width per metric."""
        out = {}
        for k, v in self.values.items():
            v = v.double()
            n = v.numel()
            mean = float(v.mean()) if n else float("nan")
            std = float(v.std()) if n > 1 else 0.0
            out[k] = {"mean": mean, "std": std, "ci95": 1.96 * std / math.sqrt(n) if n > 1 else float("nan"), "n": n}
        return out


class EpisodeCollector:
    """Accumulates `info` of finished episodes, step after step."""

    def __init__(self) -> None:
        self._chunks: dict[str, list[torch.Tensor]] = {k: [] for k in EPISODE_METRICS}

    def add(self, info: dict[str, torch.Tensor]) -> int:
        done = info["done"]
        if not bool(done.any()):
            return 0
        c = self._chunks
        c["return"].append(info["episode_return"][done].clone())
        c["length"].append(info["episode_length"][done].float())
        terms = info["episode_terms"][done] / info["episode_length"][done].float()[:, None]
        for k, name in enumerate(TERM_NAMES):
            c[name].append(terms[:, k].clone())  # per-step mean of each term
        c["coverage"].append(info["episode_coverage"][done].clone())
        c["connectivity"].append(info["episode_connectivity"][done].clone())
        c["energy_mah"].append(info["episode_energy_mah"][done].clone())
        c["nfz_violations"].append(info["episode_nfz_violations"][done].clone())
        c["altitude_m"].append(info["episode_altitude_m"][done].clone())
        c["p_los"].append(info["episode_p_los"][done].clone())
        return int(done.sum())

    def stats(self) -> EpisodeStats:
        return EpisodeStats({k: torch.cat(v) if v else torch.zeros(0) for k, v in self._chunks.items()})


def run_policy(env, policy, steps: int, progress: bool = False) -> EpisodeStats:
    """Step `env` for `steps` steps with `policy(env)`; stats of the episodes that finished."""
    collector = EpisodeCollector()
    it = range(steps)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="rollout", unit="step", leave=False)
    for _ in it:
        res = env.step(policy(env))
        collector.add(res.info)
    return collector.stats()
