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
    worlds: torch.Tensor | None = None  # (E,) int64: the world each episode ran in (pairs policies' episodes)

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
        self._worlds: list[torch.Tensor] = []

    def add(self, info: dict[str, torch.Tensor], first_world: int = 0) -> int:
        """Collect the episodes that finished in this step's `info`; world w of this batch is
        world `first_world + w` of the evaluation."""
        done = info["done"]
        if not bool(done.any()):
            return 0
        self._worlds.append(done.nonzero()[:, 0].cpu() + first_world)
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
        worlds = torch.cat(self._worlds) if self._worlds else torch.zeros(0, dtype=torch.int64)
        return EpisodeStats({k: torch.cat(v) if v else torch.zeros(0) for k, v in self._chunks.items()}, worlds)


def paired_gain(base: EpisodeStats, other: EpisodeStats, metric: str = "return") -> dict[str, float]:
    """`other` against `base` on the same worlds (one episode per world in each, as `evaluate`
    runs them): the mean per-world difference of `metric` with a normal 95% CI half-width, the
    same relative to base's mean (%), the number of pairs and a two-sided p (paired z test)."""
    if base.worlds is None or other.worlds is None:
        raise ValueError("paired_gain needs the episodes' worlds (EpisodeStats from EpisodeCollector)")
    a = dict(zip(base.worlds.tolist(), base.values[metric].double().tolist()))
    b = dict(zip(other.worlds.tolist(), other.values[metric].double().tolist()))
    common = sorted(set(a) & set(b))
    if len(common) < 2:
        raise ValueError(f"paired_gain needs episodes of at least 2 common worlds, got {len(common)}")
    d = torch.tensor([b[w] - a[w] for w in common], dtype=torch.float64)
    base_mean = float(torch.tensor([a[w] for w in common], dtype=torch.float64).mean())
    mean, se = float(d.mean()), float(d.std()) / math.sqrt(len(common))
    p = math.erfc(abs(mean) / se / math.sqrt(2)) if se > 0 else (0.0 if mean else 1.0)
    return {"diff": mean, "ci95": 1.96 * se, "pct": 100 * mean / base_mean, "pct_ci95": 100 * 1.96 * se / abs(base_mean),
            "n": len(common), "p": p}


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
