"""`tirelay eval`: a trained checkpoint or a built-in policy on fresh worlds, with 95% CIs.

Each evaluation world contributes exactly its first episode (a world whose UAVs all die
early would otherwise add several short episodes and bias the mean). Confidence
intervals over episodes are normal-approximation (1.96 s / sqrt(n); n is in the hundreds
or more); over replicas (`--replica all`) they are Student-t with S - 1 degrees of freedom.
"""

from __future__ import annotations


import torch

from tirelay.config import RelayConfig
from tirelay.rollout import EpisodeCollector, EpisodeStats
from tirelay.train.experiments.stats import mean_ci

EVAL_SEED = 1_000_003  # far from training seeds (seed .. seed + S - 1); training refuses nothing, eval checks
MAX_EVAL_WORLDS = 4096  # worlds per batch; more episodes run in further batches (seed + 1, ...)

def mean_ci_t(values: list[float]) -> dict[str, float]:
    """Mean and Student-t 95% CI half-width of a few values (e.g. one per seed)."""
    c = mean_ci(values)
    return {"mean": c["mean"], "std": c["std"] if c["n"] > 1 else 0.0, "ci95": c["half"], "n": c["n"]}


def evaluate(config: RelayConfig, make_policy, episodes: int, seed: int = EVAL_SEED,
             progress: bool = False) -> EpisodeStats:
    """First episodes of `episodes` fresh worlds under `make_policy(batch_seed)`'s policy."""
    from tirelay.env import RelayEnv

    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    collector = EpisodeCollector()
    left, batch = episodes, 0
    while left > 0:
        n = min(left, MAX_EVAL_WORLDS)
        env = RelayEnv(config, n, seed=seed + batch)
        policy = make_policy(seed + batch)
        finished = torch.zeros(n, dtype=torch.bool)
        steps = range(config.max_steps)
        if progress:
            from tqdm import tqdm

            steps = tqdm(steps, desc=f"eval {episodes - left + n}/{episodes}", unit="step", leave=False)
        for _ in steps:
            info = env.step(policy(env)).info
            first = info["done"] & ~finished
            collector.add({**info, "done": first}, first_world=episodes - left)
            finished |= info["done"]
            if bool(finished.all()):
                break
        left -= n
        batch += 1
    return collector.stats()


def across_replicas(per_replica: dict[str, dict]) -> dict[str, dict[str, float]]:
    """Per metric: mean over replicas of their episode means, with a t-based 95% CI."""
    first = next(iter(per_replica.values()))
    return {m: mean_ci_t([s[m]["mean"] for s in per_replica.values()]) for m in first}
