"""Links between UAVs and GPs, and the relay graph they form (model-notes "One step", 5-6).

Taichi twins of `link_probs_ug`, `link_probs_uu`, `interference_mw` and `relay_connectivity` in
`tirelay/reference_parts.py`. Per-world scratch and outputs live in the env's buffers.
"""

from tirelay import rng as R
from tirelay.kernels.layout import FP
from tirelay.kernels.physics import (DEG_PER_RAD, fspl_db, fspl_rayleigh_db, link_prob, los_probability,
                                     received_mw, shadowing_db, sinr_db, sinr_factor)
from tirelay.kernels.regions import (ALT_ACTION, CHANNEL_A2G, COCHANNEL, INF, I_ALT_MODE, I_CHANNEL, I_INTERFERENCE, I_M,
                                     I_N, I_N_CHANNELS, O, f32, fpv, load_f64, store_f64, u8)
from tirelay.kernels.rng import draw_bits, normal, uniform
from tirelay.kernels.runtime import ti


@ti.func
def interference_mw(is_: ti.template(), o_rssi, n_rx, o_act, tx, rx, skip, ip: ti.template()) -> ti.f64:
    """Interference at receiver rx of the link tx -> rx (docs/model.md §14): the received power
    of every live UAV w != tx on tx's channel, in mW; w != skip too (a UAV receiver's own
    signal). o_rssi: the world's (N, n_rx) RSSI scratch, float64 pairs."""
    N, nc = ip[I_N], ip[I_N_CHANNELS]
    total = 0.0
    for v in range(N):
        if v != tx and v != skip and is_[o_act + v] == 1 and v % nc == tx % nc:
            total += received_mw(load_f64(is_, o_rssi + 2 * (v * n_rx + rx)))
    return total


@ti.func
def air_ground_links(w, key, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()):
    """UAV-GP links: every link's RSSI first (kept in scratch), then every probability from
    them (with the SINR factor under interference). Returns (r_dist, r_comm, coverage, mean
    P_LoS, mean SINR dB, interference-limited fraction), the means over the live UAVs' links."""
    N, M = ip[I_N], ip[I_M]
    area, alt = fpv(fp, FP["area_m"]), fpv(fp, FP["uav_altitude_m"])
    a2g, alt_ctl = ip[I_CHANNEL] == CHANNEL_A2G, ip[I_ALT_MODE] == ALT_ACTION
    cochannel = ip[I_INTERFERENCE] == COCHANNEL
    los_a, los_b = fpv(fp, FP["los_a"]), fpv(fp, FP["los_b"])
    eta_los, eta_nlos = fpv(fp, FP["eta_los_db"]), fpv(fp, FP["eta_nlos_db"])
    sigma_los, sigma_nlos = fpv(fp, FP["sigma_los_db"]), fpv(fp, FP["sigma_nlos_db"])
    o_alt = ip[O["uav_alt"]] + w * N
    fspl_c, sigma, g_ant = fpv(fp, FP["fspl_const_db"]), fpv(fp, FP["sigma_ag_db"]), fpv(fp, FP["g_ant_db"])
    th, sc, thr = fpv(fp, FP["rssi_th_dbm"]), fpv(fp, FP["rssi_scale_db"]), fpv(fp, FP["link_threshold"])
    noise, sinr_th, sinr_sc = fpv(fp, FP["noise_mw"]), fpv(fp, FP["sinr_th_db"]), fpv(fp, FP["sinr_scale_db"])
    o_pos, o_gp = ip[O["uav_pos"]] + w * N * 2, ip[O["gp_pos"]] + w * M * 2
    o_act = ip[O["scratch_active"]] + w * N
    o_rssi = ip[O["scratch_rssi_ug"]] + w * N * M * 2
    n_active = 0
    for i in range(N):
        n_active += is_[o_act + i]
    dist_sum, p_los_sum = 0.0, 0.0
    for j in range(M):  # the losses
        gx, gy = fs[o_gp + 2 * j], fs[o_gp + 2 * j + 1]
        min_h = INF
        for i in range(N):
            los = 0
            if is_[o_act + i] == 1:
                alt_i = alt
                if alt_ctl:
                    alt_i = ti.cast(fs[o_alt + i], ti.f64)
                dx = ti.cast(fs[o_pos + 2 * i], ti.f64) - gx
                dy = ti.cast(fs[o_pos + 2 * i + 1], ti.f64) - gy
                h = ti.sqrt(dx * dx + dy * dy) * area
                d2 = ti.max(h * h + alt_i * alt_i, 1.0)
                item = i * M + j
                loss = 0.0
                if a2g:  # docs/model.md §13: LoS drawn per link; LoS links have no Rayleigh fading
                    p_los = los_probability(DEG_PER_RAD * ti.atan2(alt_i, ti.max(h, 1.0)), los_a, los_b)
                    p_los_sum += p_los
                    z = normal(draw_bits(key, R.S_SHADOW_AG, item))
                    if uniform(draw_bits(key, R.S_LOS_AG, item)) < p_los:
                        los = 1
                        loss = fspl_db(d2, fspl_c) + eta_los + sigma_los * z
                    else:
                        loss = fspl_rayleigh_db(d2, fspl_c, key, R.S_FADE_AG, item) + eta_nlos + sigma_nlos * z
                else:
                    los = 1
                    p_los_sum += 1.0
                    loss = (fspl_rayleigh_db(d2, fspl_c, key, R.S_FADE_AG, item)
                            + shadowing_db(key, R.S_SHADOW_AG, item, sigma))
                store_f64(is_, o_rssi + 2 * item, fs[ip[O["power_dbm"]] + w * N + i] + g_ant - loss)
                min_h = ti.min(min_h, h)
            bo[ip[O["los_ug"]] + (w * N + i) * M + j] = u8(los)
        dist_sum += min_h
    comm_sum, n_covered, sinr_sum, n_limited = 0.0, 0, 0.0, 0
    for j in range(M):  # the probabilities, from the losses
        best_p = 0.0
        covered = 0
        for i in range(N):
            p = 0.0
            est = 0
            limited = 0
            if is_[o_act + i] == 1:
                rssi = load_f64(is_, o_rssi + 2 * (i * M + j))
                p = link_prob(rssi, th, sc)
                if cochannel:  # docs/model.md §14
                    s = sinr_db(rssi, interference_mw(is_, o_rssi, M, o_act, i, j, -1, ip), noise)
                    factor = sinr_factor(s, sinr_th, sinr_sc)
                    sinr_sum += s
                    if factor < p:
                        n_limited += 1
                        limited = 1
                    p *= factor
                if p >= thr:
                    est = 1
                    covered = 1
                best_p = ti.max(best_p, p)
            fo[ip[O["p_ug"]] + (w * N + i) * M + j] = f32(p)
            bo[ip[O["link_ug"]] + (w * N + i) * M + j] = u8(est)
            bo[ip[O["limited_ug"]] + (w * N + i) * M + j] = u8(limited)
        bo[ip[O["covered"]] + w * M + j] = u8(covered)
        n_covered += covered
        comm_sum += best_p
    r_dist, r_comm, mean_p_los, mean_sinr, limited = 0.0, 0.0, 0.0, 0.0, 0.0
    if n_active > 0:
        d_safe, d_max = fpv(fp, FP["d_safe_ag_m"]), fpv(fp, FP["d_max_ag_m"])
        r_dist = ti.min(ti.max((d_max - dist_sum / M) / (d_max - d_safe), 0.0), 1.0)
        r_comm = comm_sum / M
        mean_p_los = p_los_sum / (n_active * M)
        mean_sinr = sinr_sum / (n_active * M)
        limited = ti.cast(n_limited, ti.f64) / (n_active * M)
    return r_dist, r_comm, ti.cast(n_covered, ti.f64) / M, mean_p_los, mean_sinr, limited


@ti.func
def uu_direction(is_: ti.template(), o_rssi, o_act, tx, rx, fp: ti.template(), ip: ti.template()):
    """(probability, limited) of the direction tx -> rx from the RSSI scratch: the probability with
    its SINR factor under interference, limited 1 where that factor is below the sensitivity factor."""
    N = ip[I_N]
    rssi = load_f64(is_, o_rssi + 2 * (tx * N + rx))
    p = link_prob(rssi, fpv(fp, FP["rssi_th_dbm"]), fpv(fp, FP["rssi_scale_db"]))
    limited = 0
    if ip[I_INTERFERENCE] == COCHANNEL:  # docs/model.md §14
        s = sinr_db(rssi, interference_mw(is_, o_rssi, N, o_act, tx, rx, rx, ip), fpv(fp, FP["noise_mw"]))
        factor = sinr_factor(s, fpv(fp, FP["sinr_th_db"]), fpv(fp, FP["sinr_scale_db"]))
        if factor < p:
            limited = 1
        p *= factor
    return p, limited


@ti.func
def uav_distance_m(fs: ti.template(), fp: ti.template(), ip: ti.template(), w, i, j) -> ti.f64:
    """Distance (m) between UAVs i and j: horizontal, 3-D with altitude control (docs/model.md §13)."""
    N = ip[I_N]
    o_pos = ip[O["uav_pos"]] + w * N * 2
    dx = ti.cast(fs[o_pos + 2 * i], ti.f64) - fs[o_pos + 2 * j]
    dy = ti.cast(fs[o_pos + 2 * i + 1], ti.f64) - fs[o_pos + 2 * j + 1]
    h = ti.sqrt(dx * dx + dy * dy) * fpv(fp, FP["area_m"])
    if ip[I_ALT_MODE] == ALT_ACTION:
        o_alt = ip[O["uav_alt"]] + w * N
        dz = ti.cast(fs[o_alt + i], ti.f64) - fs[o_alt + j]
        h = ti.sqrt(h * h + dz * dz)
    return h


@ti.func
def air_air_links(w, key, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()) -> ti.f64:
    """UAV-UAV links: every direction's RSSI first (kept in scratch), then the pair
    probabilities (the weaker direction counts). Returns r_uav."""
    N = ip[I_N]
    fspl_c, sigma, g_ant = fpv(fp, FP["fspl_const_db"]), fpv(fp, FP["sigma_aa_db"]), fpv(fp, FP["g_ant_db"])
    thr = fpv(fp, FP["link_threshold"])
    d_safe, d_max = fpv(fp, FP["d_safe_uu_m"]), fpv(fp, FP["d_max_uu_m"])
    o_act, o_pow = ip[O["scratch_active"]] + w * N, ip[O["power_dbm"]] + w * N
    o_p, o_l = ip[O["p_uu"]] + w * N * N, ip[O["link_uu"]] + w * N * N
    o_lim = ip[O["limited_uu"]] + w * N * N
    o_rssi = ip[O["scratch_rssi_uu"]] + w * N * N * 2
    for a in range(N * N):
        fo[o_p + a] = f32(0.0)
        bo[o_l + a] = u8(0)
        bo[o_lim + a] = u8(0)
    for i in range(N):  # the losses
        for j in range(i + 1, N):
            if is_[o_act + i] == 1 and is_[o_act + j] == 1:
                d = ti.max(uav_distance_m(fs, fp, ip, w, i, j), 1.0)
                ij, ji = i * N + j, j * N + i
                store_f64(is_, o_rssi + 2 * ij, fs[o_pow + i] + g_ant - (
                    fspl_rayleigh_db(d * d, fspl_c, key, R.S_FADE_AA, ij)
                    + shadowing_db(key, R.S_SHADOW_AA, ij, sigma)))
                store_f64(is_, o_rssi + 2 * ji, fs[o_pow + j] + g_ant - (
                    fspl_rayleigh_db(d * d, fspl_c, key, R.S_FADE_AA, ji)
                    + shadowing_db(key, R.S_SHADOW_AA, ji, sigma)))
    pair_sum = 0.0
    n_pairs = 0
    for i in range(N):  # the pair probabilities, from the losses
        for j in range(i + 1, N):
            if is_[o_act + i] == 1 and is_[o_act + j] == 1:
                h = uav_distance_m(fs, fp, ip, w, i, j)
                ij, ji = i * N + j, j * N + i
                p_ij, limited_ij = uu_direction(is_, o_rssi, o_act, i, j, fp, ip)
                p_ji, limited_ji = uu_direction(is_, o_rssi, o_act, j, i, fp, ip)
                p = ti.min(p_ij, p_ji)
                limited = limited_ij if p_ij <= p_ji else limited_ji  # the weaker direction's
                fo[o_p + ij] = f32(p)
                fo[o_p + ji] = f32(p)
                bo[o_lim + ij] = u8(limited)
                bo[o_lim + ji] = u8(limited)
                if p >= thr:
                    bo[o_l + ij] = u8(1)
                    bo[o_l + ji] = u8(1)
                n_pairs += 1
                if h < d_safe:
                    pair_sum += -1.0
                elif h > d_max:
                    pair_sum += -0.5
                else:
                    pair_sum += p
    r_uav = 0.0
    if n_pairs > 0:
        r_uav = pair_sum / n_pairs
    return r_uav


@ti.func
def relay_connectivity(w, is_: ti.template(), bo: ti.template(), ip: ti.template()) -> ti.f64:
    """Fraction of GP pairs joined through established links (GPs are endpoints only)."""
    N, M = ip[I_N], ip[I_M]
    o_lab = ip[O["scratch_label"]] + w * N
    o_uu, o_ug, o_mask = ip[O["link_uu"]] + w * N * N, ip[O["link_ug"]] + w * N * M, ip[O["scratch_gpmask"]] + w * M
    for i in range(N):
        is_[o_lab + i] = i
    changed = 1
    while changed == 1:  # min-label propagation over UAV-UAV links
        changed = 0
        for i in range(N):
            for j in range(N):
                if bo[o_uu + i * N + j] != 0 and is_[o_lab + j] < is_[o_lab + i]:
                    is_[o_lab + i] = is_[o_lab + j]
                    changed = 1
    for j in range(M):
        mask = 0
        for i in range(N):
            if bo[o_ug + i * M + j] != 0:
                mask |= 1 << is_[o_lab + i]
        is_[o_mask + j] = mask
    joined = 0
    for j in range(M):
        for k in range(j + 1, M):
            if (is_[o_mask + j] & is_[o_mask + k]) != 0:
                joined += 1
    conn = 0.0
    if M > 1:
        conn = ti.cast(joined, ti.f64) / (M * (M - 1) / 2)
    return conn
