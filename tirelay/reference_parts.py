"""The relay model's formulas in plain NumPy, one world at a time (float64 throughout).

Twins of the Taichi `ti.func`s of the same names; `tirelay.reference.ReferenceEnv`
composes them into reset and step. Inputs are float64 arrays (float32 state widened);
callers round what they store to float32 once. See docs/model-notes.md.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tirelay import rng
from tirelay.config import RelayConfig
from tirelay.spec import FSPL_KM_GHZ_DB, obs_segments, segments_size, state_segments

DEG_PER_RAD = 57.29577951308232  # 180 / pi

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


def elevation_deg(h_m: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
    """Elevation (degrees) of a UAV at altitude alt_m seen from a GP h_m away horizontally (floored at 1 m)."""
    return DEG_PER_RAD * np.arctan2(alt_m, np.maximum(h_m, 1.0))


def los_probability(theta_deg: np.ndarray, a: float, b: float) -> np.ndarray:
    """Al-Hourani's P_LoS = 1 / (1 + a exp(-b (theta - a))), theta in degrees (docs/model.md §13)."""
    return 1.0 / (1.0 + a * np.exp(-b * (theta_deg - a)))


def uav_altitudes_m(cfg: RelayConfig, uav_alt: np.ndarray) -> np.ndarray:
    """(N,) float64 altitudes the links use: the stored ones with altitude control, else uav_altitude_m."""
    return uav_alt if cfg.altitude_control else np.full(len(uav_alt), cfg.uav_altitude_m)


# ------------------------------------------------ co-channel interference (§14)


def received_mw(rssi: np.ndarray) -> np.ndarray:
    """Received power in mW of a link with RSSI `rssi` dBm: R = 10^((P + G_ant - PL)/10)."""
    return 10.0 ** (rssi / 10.0)


def uav_channels(cfg: RelayConfig) -> np.ndarray:
    """(N,) channel of each UAV: u mod n_channels."""
    return np.arange(cfg.n_uavs) % cfg.n_channels


def co_channel_others(cfg: RelayConfig) -> np.ndarray:
    """(N, N) float64: [u, w] = 1 where w != u shares u's channel (w interferes with u's links)."""
    c = uav_channels(cfg)
    return ((c[:, None] == c[None, :]) & ~np.eye(cfg.n_uavs, dtype=bool)).astype(np.float64)


def interference_mw(cfg: RelayConfig, rssi: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(N, X) interference at each receiver of the links u -> x with RSSIs `rssi` (N, X):
    I[u, x] = sum of R[w, x] over live w != u on u's channel. For UAV receivers (X = N)
    the caller passes a zero diagonal, so w = x adds nothing: w not in {u, x}."""
    r = np.where(active[:, None], received_mw(rssi), 0.0)
    return co_channel_others(cfg) @ r


def sinr_db(rssi: np.ndarray, interference: np.ndarray, noise_dbm: float) -> np.ndarray:
    """10 log10(R / (N_0 + I)), written RSSI - 10 log10(N_0 + I) (R in dBm is the RSSI)."""
    return rssi - 10.0 * np.log10(10.0 ** (noise_dbm / 10.0) + interference)


def sinr_factor(sinr: np.ndarray, sinr_th_db: float, sinr_scale_db: float) -> np.ndarray:
    """Logistic SINR factor of a link probability, 0.5 at the threshold SINR."""
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-(sinr - sinr_th_db) / sinr_scale_db))


# ------------------------------------------------------------------- links


class GroundLinks(NamedTuple):
    """UAV i -> GP j links, each (N, M); all 0 (False) for inactive UAVs."""

    p: np.ndarray  # link probability (the sensitivity factor, times the SINR factor with interference)
    los: np.ndarray  # bool, drawn line-of-sight (every link with channel='fspl')
    p_los: np.ndarray  # P_LoS (1 with channel='fspl')
    sinr_db: np.ndarray  # SINR in dB (interference='cochannel'; else 0)
    limited: np.ndarray  # bool, SINR factor below the sensitivity factor (interference='cochannel')


def link_probs_ug(cfg: RelayConfig, key: np.ndarray, uav_xy: np.ndarray, alt_m: np.ndarray,
                  power_dbm: np.ndarray, active: np.ndarray, gp_xy: np.ndarray) -> GroundLinks:
    """UAV i -> GP j links (see GroundLinks). All losses first, then every SINR from them."""
    n, m = len(uav_xy), len(gp_xy)
    h_m = cfg.area_m * pairwise_distance(uav_xy, gp_xy)
    alt = alt_m[:, None]
    d_m = np.maximum(np.sqrt(h_m * h_m + alt * alt), 1.0)
    item = np.arange(n * m).reshape(n, m)
    z = rng.normal(rng.draw_bits(key, rng.S_SHADOW_AG, item))
    fade = rayleigh_db(rng.draw_bits(key, rng.S_FADE_AG, item))
    if cfg.channel == "a2g":
        c = cfg.a2g
        p_los = los_probability(elevation_deg(h_m, alt), c["los_a"], c["los_b"])
        los = rng.uniform(rng.draw_bits(key, rng.S_LOS_AG, item)) < p_los
        loss = (fspl_db(d_m, cfg.freq_ghz) + np.where(los, c["eta_los_db"], c["eta_nlos_db"])
                + np.where(los, c["sigma_los_db"], c["sigma_nlos_db"]) * z + np.where(los, 0.0, fade))
    else:
        p_los, los = np.ones((n, m)), np.ones((n, m), dtype=bool)
        loss = fspl_db(d_m, cfg.freq_ghz) + cfg.sigma_ag_db * z + fade
    rssi = rssi_dbm(power_dbm[:, None], cfg.g_ant_db, loss)
    p = link_prob(rssi, cfg.rssi_th_dbm, cfg.rssi_scale_db)
    sinr, limited = np.zeros((n, m)), np.zeros((n, m), dtype=bool)
    if cfg.cochannel:
        sinr = sinr_db(rssi, interference_mw(cfg, rssi, active), cfg.noise_dbm)
        factor = sinr_factor(sinr, cfg.sinr_th_db, cfg.sinr_scale_db)
        limited = factor < p
        p = p * factor
    on = active[:, None]
    return GroundLinks(np.where(on, p, 0.0), los & on, np.where(on, p_los, 0.0),
                       np.where(on, sinr, 0.0), limited & on)


def uav_distances_m(cfg: RelayConfig, uav_xy: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
    """(N, N) UAV-UAV distances in metres: horizontal, 3-D with altitude control."""
    h_m = cfg.area_m * pairwise_distance(uav_xy, uav_xy)
    if cfg.altitude_control:
        dz = alt_m[None, :] - alt_m[:, None]
        h_m = np.sqrt(h_m * h_m + dz * dz)
    return h_m


class AirLinks(NamedTuple):
    """UAV-UAV pairs, each (N, N), symmetric; 0 (False) on the diagonal and for pairs with an inactive UAV."""

    p: np.ndarray  # pair probability: the weaker direction's (times its SINR factor with interference)
    limited: np.ndarray  # bool, the weaker direction's SINR factor below its sensitivity factor (interference='cochannel')


def link_probs_uu(cfg: RelayConfig, key: np.ndarray, d_uu_m: np.ndarray, power_dbm: np.ndarray,
                  active: np.ndarray) -> AirLinks:
    """Pair probabilities at distances d_uu_m (see AirLinks): the weaker direction counts."""
    n = len(d_uu_m)
    d_m = np.maximum(d_uu_m, 1.0)
    item = np.arange(n * n).reshape(n, n)  # i * N + j: transmitter i, receiver j
    shadow = shadowing_db(cfg.sigma_aa_db, rng.draw_bits(key, rng.S_SHADOW_AA, item))
    fade = rayleigh_db(rng.draw_bits(key, rng.S_FADE_AA, item))
    rssi = rssi_dbm(power_dbm[:, None], cfg.g_ant_db, fspl_db(d_m, cfg.freq_ghz) + shadow + fade)
    p_directed = link_prob(rssi, cfg.rssi_th_dbm, cfg.rssi_scale_db)
    both_active = active[:, None] & active[None, :] & ~np.eye(n, dtype=bool)
    limited = np.zeros((n, n), dtype=bool)
    if cfg.cochannel:  # the receiver's own transmission is no interference: a zero diagonal
        rssi_off = np.where(np.eye(n, dtype=bool), -np.inf, rssi)
        sinr = sinr_db(rssi, interference_mw(cfg, rssi_off, active), cfg.noise_dbm)
        factor = sinr_factor(sinr, cfg.sinr_th_db, cfg.sinr_scale_db)
        limited = factor < p_directed
        p_directed = p_directed * factor
    p_pair = np.minimum(p_directed, p_directed.T)
    # pair i < j takes the flag of its weaker direction (i -> j on a tie), mirrored to j, i
    upper = np.triu(np.where(p_directed <= p_directed.T, limited, limited.T), 1)
    return AirLinks(np.where(both_active, p_pair, 0.0), (upper | upper.T) & both_active)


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


def step_energy_mah(cfg: RelayConfig, moved: np.ndarray, climbed_m: np.ndarray, power_dbm: np.ndarray) -> np.ndarray:
    """Energy one live UAV spends in a step: hover + flight + climb + transmission."""
    return (cfg.e_hover_mah + cfg.k_move_mah_per_m * moved * cfg.area_m + cfg.k_climb_mah_per_m * climbed_m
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


def r_uav(cfg: RelayConfig, d_uu_m: np.ndarray, active: np.ndarray, p_uu: np.ndarray) -> float:
    """Mean over active pairs of -1 (too close), -0.5 (too far) or the pair probability;
    d_uu_m: (N, N) distances (`uav_distances_m`)."""
    idx = np.flatnonzero(active)
    if len(idx) < 2:
        return 0.0
    i, j = np.triu_indices(len(idx), 1)
    i, j = idx[i], idx[j]
    h_m = d_uu_m[i, j]
    score = np.where(h_m < cfg.d_safe_uu_m, -1.0, np.where(h_m > cfg.d_max_uu_m, -0.5, p_uu[i, j]))
    return float(score.mean())


# ------------------------------------------------------ observation, state


def power_fraction(cfg: RelayConfig, power_dbm: np.ndarray) -> np.ndarray:
    """(P - power_min) / (power_max - power_min): powers as the observation and state hold them."""
    return (power_dbm - cfg.power_min_dbm) / (cfg.power_max_dbm - cfg.power_min_dbm)


def channel_fraction(cfg: RelayConfig) -> np.ndarray:
    """(N,) c / n_channels: channels as the observation and state hold them."""
    return uav_channels(cfg) / cfg.n_channels


def altitude_fraction(cfg: RelayConfig, alt_m: np.ndarray) -> np.ndarray:
    """(h - alt_min) / (alt_max - alt_min): altitudes as the observation and state hold them."""
    return (alt_m - cfg.alt_min_m) / (cfg.alt_max_m - cfg.alt_min_m)


def observation(cfg: RelayConfig, i: int, uav_xy: np.ndarray, uav_alt: np.ndarray, battery: np.ndarray,
                power_dbm: np.ndarray, alive: np.ndarray, t: int, gp_xy: np.ndarray,
                covered: np.ndarray, zones: np.ndarray) -> np.ndarray:
    """UAV i's observation (obs_dim,) float32; zeros if it is dead. zones: (K, 3) present;
    uav_alt: (N,) stored altitudes (m), read with altitude control only."""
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
        "own_power": power_fraction(cfg, power_dbm[i]),
        "own_alt": altitude_fraction(cfg, uav_alt[i]) if cfg.altitude_control else [],
        "own_channel": channel_fraction(cfg)[i] if cfg.cochannel else [],
        "time": t / cfg.max_steps, "gp_rel": gp_xy - p, "gp_covered": covered,
        "uav_rel": uav_xy[others] - p,
        "uav_rel_alt": (uav_alt[others] - uav_alt[i]) / (cfg.alt_max_m - cfg.alt_min_m) if cfg.altitude_control else [],
        "uav_alive": alive[others],
        "uav_power": power_fraction(cfg, power_dbm[others]) if cfg.cochannel else [],
        "uav_same_channel": uav_channels(cfg)[others] == uav_channels(cfg)[i] if cfg.cochannel else [],
        "nfz": slots})


def _by_segment(segments, values: dict) -> np.ndarray:
    """The flat vector with each named segment (tirelay.spec) holding its value: float64
    values, one float32 cast at the end."""
    out = np.zeros(segments_size(segments), dtype=np.float64)
    for name, seg in segments.items():
        out[seg.slice] = np.asarray(values[name], dtype=np.float64).ravel()
    return out.astype(np.float32)


def global_state(cfg: RelayConfig, uav_xy: np.ndarray, uav_alt: np.ndarray, battery: np.ndarray,
                 alive: np.ndarray, t: int, gp_xy: np.ndarray, covered: np.ndarray, nfz: np.ndarray,
                 nfz_count: int, power_dbm: np.ndarray) -> np.ndarray:
    """The critic's state (state_dim,) float32. nfz: (K_max, 3), zero rows for absent zones."""
    present = np.arange(cfg.k_max) < nfz_count
    return _by_segment(state_segments(cfg), {
        "uav_pos": uav_xy, "uav_alt": altitude_fraction(cfg, uav_alt) if cfg.altitude_control else [],
        "gp_pos": gp_xy, "nfz": nfz, "gp_covered": covered, "battery": battery / cfg.battery_mah,
        "alive": alive, "nfz_present": present, "time": t / cfg.max_steps,
        "uav_power": power_fraction(cfg, power_dbm) if cfg.cochannel else [],
        "uav_channel": channel_fraction(cfg) if cfg.cochannel else []})
