"""The evidence that the task is not degenerate (`tirelay calibrate`, docs/calibration.md):
link probability against distance, and built-in policies run on a batch of worlds."""

from __future__ import annotations

import math

import numpy as np

from tirelay.config import RelayConfig

# the grid of `tirelay calibrate`'s link-probability table
POWERS_DBM = (20, 30, 35, 40, 45, 50)
DISTANCES_M = (250, 500, 1000, 2000, 3000, 5000, 8000)


def evaluate_policy(config: RelayConfig, policy_name: str, worlds: int, steps: int, seed: int, progress=False):
    """Episode statistics of a built-in policy run for `steps` steps on `worlds` worlds."""
    from tirelay.env import RelayEnv
    from tirelay.policies import make_policy
    from tirelay.rollout import run_policy

    env = RelayEnv(config, worlds, seed=seed)
    return run_policy(env, make_policy(policy_name, config, seed=seed), steps, progress=progress)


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
