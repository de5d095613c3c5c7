"""The evidence that the task is not degenerate (`tirelay calibrate`, docs/calibration.md):
link probability against distance, and built-in policies run on a batch of worlds."""

from __future__ import annotations

import math

import numpy as np

from tirelay.config import RelayConfig

# the grid of `tirelay calibrate`'s link-probability table
POWERS_DBM = (20, 30, 35, 40, 45, 50)
DISTANCES_M = (250, 500, 1000, 2000, 3000, 5000, 8000)
# channel="a2g": P_LoS by elevation, and the altitude trade-off at ALTITUDE_POWER_DBM
ELEVATIONS_DEG = (5, 10, 15, 20, 30, 45, 60, 90)
ALTITUDES_M = (50, 100, 150, 200, 300, 500)
ALTITUDE_POWER_DBM = 40
# interference="cochannel" (docs/model.md §14): the SINR threshold's grid around the config's, and the
# policies measured at each point, at one shared channel and at a channel per UAV
SINR_OFFSETS_DB = (-6, -3, 0, 3, 6)
HOVER_POWERS_DBM = (30, 35, 40, 45)
INTERFERENCE_POLICIES = (("random", "random", {}),
                         *((f"hover {p} dBm", "hover", {"power_dbm": float(p)}) for p in HOVER_POWERS_DBM),
                         ("heuristic, interference-blind", "heuristic", {"interference_aware": False}),
                         ("heuristic", "heuristic", {}))


def evaluate_policy(config: RelayConfig, policy_name: str, worlds: int, steps: int, seed: int, progress=False,
                    **policy_kwargs):
    """Episode statistics of a built-in policy run for `steps` steps on `worlds` worlds."""
    from tirelay.env import RelayEnv
    from tirelay.policies import make_policy
    from tirelay.rollout import run_policy

    env = RelayEnv(config, worlds, seed=seed)
    return run_policy(env, make_policy(policy_name, config, seed=seed, **policy_kwargs), steps, progress=progress)


def interference_point(config: RelayConfig, policy_name: str, worlds: int, seed: int, **policy_kwargs) -> dict:
    """One episode in each of `worlds` worlds: the means of return, coverage, relay connectivity and
    energy per episode, and of the step's `interference_limited` fraction over every world-step."""
    from tirelay.env import RelayEnv
    from tirelay.policies import make_policy
    from tirelay.rollout import EpisodeCollector

    env = RelayEnv(config, worlds, seed=seed)
    policy = make_policy(policy_name, config, seed=seed, **policy_kwargs)
    collector, limited = EpisodeCollector(), 0.0
    for _ in range(config.max_steps):
        info = env.step(policy(env)).info
        collector.add(info)
        limited += float(info["interference_limited"].double().mean())
    summary = collector.stats().summary()
    out = {k: summary[k]["mean"] for k in ("return", "coverage", "connectivity", "energy_mah")}
    return {**out, "return_ci95": summary["return"]["ci95"], "interference_limited": limited / config.max_steps}


def interference_grid(config: RelayConfig, worlds: int, seed: int, progress=None) -> list[dict]:
    """`interference_point` of every INTERFERENCE_POLICIES entry at n_channels 1 and N (one channel
    shared by all, one per UAV) and sinr_th_db at config's + SINR_OFFSETS_DB; `progress(row)`
    after each point."""
    rows = []
    for n_channels in sorted({1, config.n_uavs}):
        for offset in SINR_OFFSETS_DB:
            th = config.sinr_th_db + offset
            cfg = config.replace(interference="cochannel", n_channels=n_channels, sinr_th_db=th)
            for label, name, kwargs in INTERFERENCE_POLICIES:
                row = {"n_channels": n_channels, "sinr_th_db": th, "policy": label,
                       **interference_point(cfg, name, worlds, seed, **kwargs)}
                rows.append(row)
                if progress:
                    progress(row)
    return rows


def link_curve(config: RelayConfig, powers_dbm, distances_m, air_to_air=False, samples=20000, seed=0,
               altitude_m: float | None = None):
    """Mean link probability over the channel's draws (shadowing, fading and, with
    channel="a2g", LoS/NLoS) for each (power, horizontal distance), at `altitude_m`
    (default uav_altitude_m). With interference="cochannel", of a link no other UAV shares a
    channel with: its SINR factor is that of the noise floor alone (docs/model.md §14)."""
    from tirelay.reference_parts import elevation_deg, fspl_db, link_prob, los_probability, sinr_db, sinr_factor

    rng = np.random.default_rng(seed)
    alt = config.uav_altitude_m if altitude_m is None else altitude_m
    z = rng.standard_normal(samples)
    ray = -10 * np.log10(rng.exponential(1.0, samples).clip(1e-12))
    u = rng.random(samples)
    a2g = config.channel == "a2g" and not air_to_air
    out = []
    for p in powers_dbm:
        row = []
        for h in distances_m:
            d = max(h, 1.0) if air_to_air else math.sqrt(h * h + alt ** 2)
            fspl = fspl_db(np.float64(d), config.freq_ghz)
            if a2g:
                c = config.a2g
                los = u < los_probability(elevation_deg(np.float64(h), alt), c["los_a"], c["los_b"])
                loss = fspl + np.where(los, c["eta_los_db"] + c["sigma_los_db"] * z,
                                       c["eta_nlos_db"] + c["sigma_nlos_db"] * z + ray)
            else:
                loss = fspl + (config.sigma_aa_db if air_to_air else config.sigma_ag_db) * z + ray
            rssi = p + config.g_ant_db - loss
            prob = link_prob(rssi, config.rssi_th_dbm, config.rssi_scale_db)
            if config.cochannel:
                prob = prob * sinr_factor(sinr_db(rssi, 0.0, config.noise_dbm), config.sinr_th_db, config.sinr_scale_db)
            row.append(float(prob.mean()))
        out.append(row)
    return out


def los_curve(config: RelayConfig, elevations_deg) -> dict[str, list[float]]:
    """P_LoS at each elevation (degrees) for every environment preset (docs/model.md §13)."""
    from tirelay.config import A2G_PRESETS
    from tirelay.reference_parts import los_probability

    theta = np.asarray(elevations_deg, dtype=np.float64)
    out = {}
    for name in A2G_PRESETS:
        c = config.replace(channel="a2g", environment=name, los_a=None, los_b=None).a2g
        out[name] = [float(v) for v in los_probability(theta, c["los_a"], c["los_b"])]
    return out
