"""Helpers of the env-level tests (tests/ is on sys.path under pytest: `from env_helpers import ...`)."""

from __future__ import annotations

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import make_policy


def stepped_env(cfg: RelayConfig, worlds: int, steps: int, seed: int, policy_seed: int) -> RelayEnv:
    """A RelayEnv after `steps` steps of the random policy: worlds mid-episode, links drawn."""
    env = RelayEnv(cfg, worlds, seed=seed)
    env.reset()
    policy = make_policy("random", cfg, seed=policy_seed)
    for _ in range(steps):
        env.step(policy(env))
    return env
