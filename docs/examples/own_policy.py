"""Your own policy on the batched env: a plain function of the env's state, stepped by hand.

    python docs/examples/own_policy.py                  # 1024 worlds, one 200-step episode each
    python docs/examples/own_policy.py --worlds 64 --max-steps 50

The policy below sends UAV i towards ground platform i (modulo M) and transmits at 40 dBm:
a few lines, no learning. It runs on every world at once; `env.uav_pos`, `env.gp_pos`,
`env.alive` are (W, N, 2), (W, M, 2), (W, N) views of the simulator's state, and an action is
(a_x, a_y, a_p) per UAV, a_x and a_y in [-0.1, 0.1] map units, a_p in dBm. The same worlds
are then played by the built-in heuristic, for scale.
"""

from __future__ import annotations

import argparse

import torch

from tirelay import RelayConfig, RelayEnv
from tirelay.policies import make_policy


def chase_a_platform(env: RelayEnv, power_dbm: float = 40.0) -> torch.Tensor:
    """(W, N, 3) actions: UAV i flies at most move_max towards GP i mod M."""
    cfg = env.config
    targets = env.gp_pos[:, torch.arange(cfg.n_uavs) % cfg.n_ground]          # (W, N, 2)
    step = (targets - env.uav_pos).clamp(-cfg.move_max, cfg.move_max)         # map units
    power = torch.full(step.shape[:2] + (1,), power_dbm)
    return torch.cat([step, power], dim=-1)


def episode_returns(config: RelayConfig, policy, worlds: int, seed: int) -> torch.Tensor:
    """(worlds,) the return of each world's first episode under `policy(env)`."""
    env = RelayEnv(config, num_worlds=worlds, seed=seed)
    env.reset()
    returns = torch.full((worlds,), float("nan"))
    for _ in range(config.max_steps):
        res = env.step(policy(env))
        done = res.info["done"]                        # worlds that finished this step (and reset)
        first = done & returns.isnan()
        returns[first] = res.info["episode_return"][first]
    return returns


def main(argv: list[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=1024)
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    config = RelayConfig(max_steps=args.max_steps)
    heuristic = make_policy("heuristic", config, seed=args.seed)
    results = {}
    for name, policy in (("chase a platform", chase_a_platform), ("heuristic", heuristic)):
        r = episode_returns(config, policy, args.worlds, args.seed)
        results[name] = float(r.mean())
        print(f"{name:>16}: return {r.mean():.1f} ± {1.96 * r.std() / len(r) ** 0.5:.1f} over {len(r)} episodes")
    return results


if __name__ == "__main__":
    main()
