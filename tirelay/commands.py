"""The `rollout` and `calibrate` commands."""

from __future__ import annotations

import argparse
import math

import numpy as np

from tirelay.cli.options import write_json
from tirelay.config import RelayConfig
from tirelay.tables import format_table, metrics_table


def evaluate_policy(config: RelayConfig, policy_name: str, worlds: int, steps: int, seed: int, progress=False):
    from tirelay.env import RelayEnv
    from tirelay.policies import make_policy
    from tirelay.rollout import run_policy

    env = RelayEnv(config, worlds, seed=seed)
    return run_policy(env, make_policy(policy_name, config, seed=seed), steps, progress=progress)


def cmd_rollout(args: argparse.Namespace, config: RelayConfig) -> int:
    stats = evaluate_policy(config, args.policy, args.worlds, args.steps, args.seed, progress=True)
    if stats.episodes == 0:
        print(f"no episode finished within {args.steps} steps (max_steps={config.max_steps}); run longer")
        return 1
    summary = stats.summary()
    print(f"policy {args.policy}: {stats.episodes} episodes over {args.worlds} worlds "
          f"(mean ± 95% CI half-width)")
    print(metrics_table({args.policy: summary}))
    write_json(args.json, {"policy": args.policy, "worlds": args.worlds, "steps": args.steps,
                            "seed": args.seed, "config": config.to_dict(), "metrics": summary})
    return 0


def link_curve(config: RelayConfig, powers_dbm, distances_m, air_to_air=False, samples=20000, seed=0):
    """Mean link probability over shadowing and fading, for each (power, horizontal distance)."""
    from tirelay.reference_parts import fspl_db, link_prob

    rng = np.random.default_rng(seed)
    sigma = config.sigma_aa_db if air_to_air else config.sigma_ag_db
    x = sigma * rng.standard_normal(samples)
    ray = -10 * np.log10(rng.exponential(1.0, samples).clip(1e-12))
    out = []
    for p in powers_dbm:
        row = []
        for h in distances_m:
            d = max(h, 1.0) if air_to_air else math.sqrt(h * h + config.uav_altitude_m ** 2)
            rssi = p + config.g_ant_db - (fspl_db(np.float64(d), config.freq_ghz) + x + ray)
            row.append(float(link_prob(rssi, config.rssi_th_dbm, config.rssi_scale_db).mean()))
        out.append(row)
    return out


def cmd_calibrate(args: argparse.Namespace, config: RelayConfig) -> int:
    powers = [20, 30, 35, 40, 45, 50]
    dists = [250, 500, 1000, 2000, 3000, 5000, 8000]
    curves = link_curve(config, powers, dists)
    print("mean air-ground link probability (over shadowing and Rayleigh fading) by transmit power and "
          "horizontal distance")
    print(format_table(["power \\ dist"] + [f"{d} m" for d in dists],
                       [[f"{p} dBm"] + [f"{v:.2f}" for v in row] for p, row in zip(powers, curves)]))
    print()
    summaries = {}
    for name in ("random", "hover", "heuristic"):
        summaries[name] = evaluate_policy(config, name, args.worlds, config.max_steps, args.seed).summary()
    print(f"built-in policies, one episode in each of {args.worlds} worlds (mean ± 95% CI half-width)")
    print(metrics_table(summaries))
    ret = {n: summaries[n]["return"] for n in summaries}
    best_floor = max(ret["random"]["mean"], ret["hover"]["mean"])
    lead = ret["heuristic"]["mean"] - best_floor
    ok = lead > 3 * (ret["heuristic"]["ci95"] + max(ret["random"]["ci95"], ret["hover"]["ci95"]))
    print()
    print(f"heuristic leads the better of random/hover by {lead:.1f} return "
          f"({100 * lead / abs(best_floor):.0f}%): {'not degenerate' if ok else 'WARNING: heuristic does not clearly win'}")
    write_json(args.json, {"config": config.to_dict(), "link_probability": {
        "powers_dbm": powers, "distances_m": dists, "air_ground": curves},
        "policies": summaries, "heuristic_lead": lead, "heuristic_clearly_wins": bool(ok)})
    return 0 if ok else 1
