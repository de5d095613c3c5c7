"""The relay model's formulas in plain NumPy, one world at a time (float64 throughout).

Twins of the Taichi `ti.func`s of the same names; `tirelay.reference.ReferenceEnv`
composes them into reset and step. Inputs are float64 arrays (float32 state widened);
callers round what they store to float32 once. See docs/model-notes.md.
"""

from __future__ import annotations

import numpy as np

from tirelay import rng
from tirelay.config import RelayConfig
from tirelay.spec import FSPL_KM_GHZ_DB, obs_segments, segments_size, state_segments

# ------------------------------------------------------------------ geometry


def distance(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Euclidean length, written out (not hypot) so both implementations agree."""
    return np.sqrt(dx * dx + dy * dy)


def pairwise_distance(a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
    """(n, 2), (m, 2) -> (n, m) distances in the units of the inputs."""
    dx = b_xy[None, :, 0] - a_xy[:, None, 0]
    dy = b_xy[None, :, 1] - a_xy[:, None, 1]
    return distance(dx, dy)


def inside_any_zone(xy: np.ndarray, zones: np.ndarray) -> np.ndarray:
    """(n, 2) points, (K, 3) present zones (cx, cy, r) -> (n,) bool: |p - c| < r for some zone."""
    if len(zones) == 0:
        return np.zeros(len(xy), dtype=bool)
    return (pairwise_distance(xy, zones[:, :2]) < zones[None, :, 2]).any(axis=1)


def explore_cell(xy: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2) positions -> (row, col) explore-grid indices; x selects the row."""
    row = np.minimum(np.floor(xy[:, 0] * cells), cells - 1).astype(np.int64)
    col = np.minimum(np.floor(xy[:, 1] * cells), cells - 1).astype(np.int64)
    return row, col


# ------------------------------------------------------------ communication


def fspl_db(d_m: np.ndarray, freq_ghz: float) -> np.ndarray:
    """Free-space path loss (dB) at distance d_m metres."""
    return 20.0 * np.log10(d_m / 1000.0) + 20.0 * np.log10(freq_ghz) + FSPL_KM_GHZ_DB


def shadowing_db(sigma_db: float, bits: np.ndarray) -> np.ndarray:
    """Log-normal shadowing X ~ N(0, sigma^2) dB."""
    return sigma_db * rng.normal(bits)


def rayleigh_db(bits: np.ndarray) -> np.ndarray:
    """Rayleigh fading loss -10 log10(g), g ~ Exp(1) (never 0, so the loss is finite)."""
    return -10.0 * np.log10(rng.exp1(bits))


def rssi_dbm(power_dbm: np.ndarray, g_ant_db: float, loss_db: np.ndarray) -> np.ndarray:
    return power_dbm + g_ant_db - loss_db


def link_prob(rssi: np.ndarray, rssi_th_dbm: float, rssi_scale_db: float) -> np.ndarray:
    """Logistic link probability, 0.5 at the threshold RSSI."""
    with np.errstate(over="ignore"):  # exp(+large) = inf gives probability 0, as it should
        return 1.0 / (1.0 + np.exp(-(rssi - rssi_th_dbm) / rssi_scale_db))


def link_probs_ug(cfg: RelayConfig, key: np.ndarray, uav_xy: np.ndarray, power_dbm: np.ndarray,
                  active: np.ndarray, gp_xy: np.ndarray) -> np.ndarray:
    """(N, M) UAV i -> GP j link probabilities; 0 for inactive UAVs."""
    n, m = len(uav_xy), len(gp_xy)
    h_m = cfg.area_m * pairwise_distance(uav_xy, gp_xy)
    d_m = np.maximum(np.sqrt(h_m * h_m + cfg.uav_altitude_m * cfg.uav_altitude_m), 1.0)
    item = np.arange(n * m).reshape(n, m)
    shadow = shadowing_db(cfg.sigma_ag_db, rng.draw_bits(key, rng.S_SHADOW_AG, item))
    fade = rayleigh_db(rng.draw_bits(key, rng.S_FADE_AG, item))
    rssi = rssi_dbm(power_dbm[:, None], cfg.g_ant_db, fspl_db(d_m, cfg.freq_ghz) + shadow + fade)
    p = link_prob(rssi, cfg.rssi_th_dbm, cfg.rssi_scale_db)
    return np.where(active[:, None], p, 0.0)


def link_probs_uu(cfg: RelayConfig, key: np.ndarray, uav_xy: np.ndarray, power_dbm: np.ndarray,
                  active: np.ndarray) -> np.ndarray:
    """(N, N) pair probabilities: the weaker direction; symmetric, 0 on the diagonal and
    for pairs with an inactive UAV."""
    n = len(uav_xy)
    h_m = cfg.area_m * pairwise_distance(uav_xy, uav_xy)
    d_m = np.maximum(h_m, 1.0)
    item = np.arange(n * n).reshape(n, n)  # i * N + j: transmitter i, receiver j
    shadow = shadowing_db(cfg.sigma_aa_db, rng.draw_bits(key, rng.S_SHADOW_AA, item))
    fade = rayleigh_db(rng.draw_bits(key, rng.S_FADE_AA, item))
    rssi = rssi_dbm(power_dbm[:, None], cfg.g_ant_db, fspl_db(d_m, cfg.freq_ghz) + shadow + fade)
    p_directed = link_prob(rssi, cfg.rssi_th_dbm, cfg.rssi_scale_db)
    p_pair = np.minimum(p_directed, p_directed.T)
    both_active = active[:, None] & active[None, :] & ~np.eye(n, dtype=bool)
    return np.where(both_active, p_pair, 0.0)


def relay_connectivity(link_ug: np.ndarray, link_uu: np.ndarray) -> float:
    """Fraction of GP pairs joined through UAV relays.

    link_ug: (N, M) bool established UAV-GP links; link_uu: (N, N) bool, symmetric.
    GPs j, k are joined when one connected component of UAVs holds a UAV linked to j and
    a UAV linked to k (GPs are endpoints only). 0 with fewer than two GPs.
    """
    n, m = link_ug.shape
    if m < 2:
        return 0.0
    reach = (np.eye(n, dtype=bool) | link_uu).astype(np.int64)
    while True:  # transitive closure by repeated squaring
        closer = ((reach @ reach) > 0).astype(np.int64)
        if np.array_equal(closer, reach):
            break
        reach = closer
    ug = link_ug.astype(np.int64)
    joined = (ug.T @ reach @ ug) > 0  # (M, M)
    return float(joined[np.triu_indices(m, 1)].sum()) / (m * (m - 1) / 2)


# ------------------------------------------------------------------- energy


def step_energy_mah(cfg: RelayConfig, moved: np.ndarray, power_dbm: np.ndarray) -> np.ndarray:
    """Energy one live UAV spends in a step: hover + flight + transmission."""
    return (cfg.e_hover_mah + cfg.k_move_mah_per_m * moved * cfg.area_m
            + cfg.k_comm_mah_per_w * 10.0 ** (power_dbm / 10.0) / 1000.0)


# ----------------------------------------------------------- reward terms


def r_dist(cfg: RelayConfig, uav_xy: np.ndarray, active: np.ndarray, gp_xy: np.ndarray) -> float:
    """Mean GP distance to the nearest active UAV, mapped to [0, 1]; 0 with none."""
    if not active.any():
        return 0.0
    h_m = cfg.area_m * pairwise_distance(uav_xy[active], gp_xy)
    d_mean = h_m.min(axis=0).mean()
    return float(np.clip((cfg.d_max_ag_m - d_mean) / (cfg.d_max_ag_m - cfg.d_safe_ag_m), 0.0, 1.0))


def r_comm(p_ug: np.ndarray, active: np.ndarray) -> float:
    """Mean over GPs of the best link probability from an active UAV; 0 with none."""
    if not active.any():
        return 0.0
    return float(p_ug[active].max(axis=0).mean())


def r_uav(cfg: RelayConfig, uav_xy: np.ndarray, active: np.ndarray, p_uu: np.ndarray) -> float:
    """Mean over active pairs of -1 (too close), -0.5 (too far) or the pair probability."""
    idx = np.flatnonzero(active)
    if len(idx) < 2:
        return 0.0
    i, j = np.triu_indices(len(idx), 1)
    i, j = idx[i], idx[j]
    h_m = cfg.area_m * distance(uav_xy[j, 0] - uav_xy[i, 0], uav_xy[j, 1] - uav_xy[i, 1])
    score = np.where(h_m < cfg.d_safe_uu_m, -1.0, np.where(h_m > cfg.d_max_uu_m, -0.5, p_uu[i, j]))
    return float(score.mean())


# ------------------------------------------------------ observation, state


def observation(cfg: RelayConfig, i: int, uav_xy: np.ndarray, battery: np.ndarray,
                power_dbm: np.ndarray, alive: np.ndarray, t: int, gp_xy: np.ndarray,
                covered: np.ndarray, zones: np.ndarray) -> np.ndarray:
    """UAV i's observation (obs_dim,) float32; zeros if it is dead. zones: (K, 3) present."""
    if not alive[i]:
        return np.zeros(cfg.obs_dim, dtype=np.float32)
    p = uav_xy[i]
    others = [k for k in range(cfg.n_uavs) if k != i]
    slots = np.zeros((cfg.obs_nfz, 4))
    if len(zones) > 0 and cfg.obs_nfz > 0:
        edge = distance(zones[:, 0] - p[0], zones[:, 1] - p[1]) - zones[:, 2]
        nearest = np.argsort(edge, kind="stable")[: cfg.obs_nfz]
        slots[: len(nearest), :2] = zones[nearest, :2] - p
        slots[: len(nearest), 2] = zones[nearest, 2]
        slots[: len(nearest), 3] = 1.0
    return _by_segment(obs_segments(cfg), {
        "own_pos": p, "own_battery": battery[i] / cfg.battery_mah,
        "own_power": (power_dbm[i] - cfg.power_min_dbm) / (cfg.power_max_dbm - cfg.power_min_dbm),
        "time": t / cfg.max_steps, "gp_rel": gp_xy - p, "gp_covered": covered,
        "uav_rel": uav_xy[others] - p, "uav_alive": alive[others], "nfz": slots})


def _by_segment(segments, values: dict) -> np.ndarray:
    """The flat vector with each named segment (tirelay.spec) holding its value: float64
    values, one float32 cast at the end."""
    out = np.zeros(segments_size(segments), dtype=np.float64)
    for name, seg in segments.items():
        out[seg.slice] = np.asarray(values[name], dtype=np.float64).ravel()
    return out.astype(np.float32)


def global_state(cfg: RelayConfig, uav_xy: np.ndarray, battery: np.ndarray, alive: np.ndarray,
                 t: int, gp_xy: np.ndarray, covered: np.ndarray, nfz: np.ndarray,
                 nfz_count: int) -> np.ndarray:
    """The critic's state (state_dim,) float32. nfz: (K_max, 3), zero rows for absent zones."""
    present = np.arange(cfg.k_max) < nfz_count
    return _by_segment(state_segments(cfg), {
        "uav_pos": uav_xy, "gp_pos": gp_xy, "nfz": nfz, "gp_covered": covered, "battery": battery / cfg.battery_mah,
        "alive": alive, "nfz_present": present, "time": t / cfg.max_steps})
