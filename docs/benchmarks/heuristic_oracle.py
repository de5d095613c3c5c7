"""How much a per-world choice among the heuristic's variants could add (docs/strong-recipe.md).

Plays each of 12 variants of HeuristicPolicy (cohesion x power margin) on the same 1000
evaluation worlds as `tirelay eval --policy heuristic --episodes 1000` and, per world, keeps
the best variant's return in hindsight. Draws are keyed by world, episode and step, not by the
policy, so every variant meets the same fading and GP motion: the per-world maximum is the
return of an oracle that knows in advance which variant suits each world.

    python docs/benchmarks/heuristic_oracle.py
"""

from __future__ import annotations

import itertools

import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import HeuristicPolicy
from tirelay.train.evaluate import EVAL_SEED

WORLDS = 1000


def first_episode_returns(cfg: RelayConfig, policy) -> torch.Tensor:
    """(WORLDS,) the return of each world's first episode, by world."""
    env = RelayEnv(cfg, WORLDS, seed=EVAL_SEED)
    ret = torch.full((WORLDS,), float("nan"))
    for _ in range(cfg.max_steps):
        info = env.step(policy(env)).info
        first = info["done"] & ret.isnan()
        ret = torch.where(first, info["episode_return"], ret)
    return ret


if __name__ == "__main__":
    cfg = RelayConfig()
    grid = list(itertools.product([0.0, 0.15, 0.3, 0.45], [0.0, 3.0, 6.0]))
    returns = {}
    for cohesion, margin in grid:
        returns[cohesion, margin] = r = first_episode_returns(cfg, HeuristicPolicy(cfg, cohesion=cohesion,
                                                                                    margin_db=margin))
        print(f"cohesion {cohesion}, margin {margin:g} dB: {float(r.mean()):.1f}", flush=True)
    table = torch.stack(list(returns.values()))  # (variants, worlds)
    builtin = float(returns[0.15, 6.0].mean())
    best = max(float(r.mean()) for r in returns.values())
    oracle = float(table.amax(0).mean())
    share = torch.bincount(table.argmax(0), minlength=len(grid)).tolist()
    print(f"built-in {builtin:.1f}; best single variant {best:.1f} ({100 * (best / builtin - 1):+.1f}%); "
          f"per-world oracle over {len(grid)} variants {oracle:.1f} ({100 * (oracle / builtin - 1):+.1f}%)")
    print("worlds won by each variant:", dict(zip([f"{c}/{m:g}" for c, m in grid], share)))
