"""A trained policy from Python: load a run's checkpoint and step it on a world of your own.

    tirelay train --algo mixgreedy --steps 1e6 --out runs/quickstart    # or any run folder
    python docs/examples/trained_policy.py runs/quickstart
    python docs/examples/trained_policy.py runs/quickstart --worlds 64 --replica 1

`load_policy(run folder or checkpoint.pt)` gives the policy and the config it was trained
on. The policy is a function `policy(env) -> (W, N, A)` actions in env units that reads only
each UAV's observation, so it runs on any config with the same observation size: here 13
no-fly zones in 'block' mode instead of the training world's (the observation always holds the
`obs_nfz` nearest zones). `deterministic=True` (the default) acts with the policy's means, as
`tirelay eval` does; False samples. A policy trained with `--encoder set` also runs at other
`n_uavs` and `n_ground`.
"""

from __future__ import annotations

import argparse

import torch

from tirelay import RelayEnv
from tirelay.train.checkpoint import load_policy


def main(argv: list[str] | None = None) -> float:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a run folder (or its checkpoint.pt)")
    p.add_argument("--replica", type=int, default=0, help="which of the run's seeds (default 0)")
    p.add_argument("--worlds", type=int, default=256)
    args = p.parse_args(argv)

    policy, trained_on = load_policy(args.run, replica=args.replica, deterministic=True)
    config = trained_on.replace(n_nfz=13, nfz_mode="block")      # a harder world than the training one
    env = RelayEnv(config, num_worlds=args.worlds, seed=12345)
    env.reset()
    returns = torch.full((args.worlds,), float("nan"))
    coverage = torch.full((args.worlds,), float("nan"))
    for _ in range(config.max_steps):                             # every world's first episode
        info = env.step(policy(env)).info
        first = info["done"] & returns.isnan()                    # a world that ran out of battery resets early
        returns[first] = info["episode_return"][first]
        coverage[first] = info["episode_coverage"][first]         # the episode's mean fraction of GPs covered
    print(f"{args.run} (replica {args.replica}) with 13 blocking zones: return {returns.mean():.1f}, "
          f"mean coverage {coverage.mean():.3f} over {args.worlds} worlds")
    return float(returns.mean())


if __name__ == "__main__":
    main()
