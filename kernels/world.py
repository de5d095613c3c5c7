"""Reset and step of one world as Taichi functions, and the two kernels over W worlds.

Follows docs/model-notes.md line by line (twin: `tirelay/reference.py`). Each world is
stepped serially by one thread; worlds run in parallel. Dimensions and offsets come from
the int block `ip`, float parameters from `fp` (see `layout.py`), so one compiled kernel
serves every config.
"""

from tirelay import rng as R
from tirelay.kernels.layout import FP, IP
from tirelay.kernels.physics import fspl_rayleigh_db, link_prob, shadowing_db
from tirelay.kernels.rng import TWO_PI, draw_bits, uniform, world_key
from tirelay.kernels.runtime import ti

MODE_BLOCK = 1
MODE_DESTROY = 2
INF = 1e300

# int slots, as compile-time constants
I_N, I_M, I_K, I_C, I_D, I_S = IP["N"], IP["M"], IP["K"], IP["C"], IP["D"], IP["S"]
I_OBS_NFZ, I_MODE, I_MAX_STEPS, I_TRIES = IP["OBS_NFZ"], IP["MODE"], IP["MAX_STEPS"], IP["SPAWN_TRIES"]
I_K_LO, I_K_HI = IP["K_LO"], IP["K_HI"]
O = {name[4:].lower(): idx for name, idx in IP.items() if name.startswith("OFF_")}


@ti.func
def f32(x):
    return ti.cast(x, ti.f32)


@ti.func
def u8(x):
    return ti.cast(x, ti.u8)


@ti.func
def nfz_inside(fs: ti.template(), ip: ti.template(), w, n_zones, x, y) -> ti.i32:
    """1 if (x, y) lies strictly inside one of the world's present zones."""
    K = ip[I_K]
    o = ip[O["nfz"]] + w * K * 3
    inside = 0
    for k in range(n_zones):
        dx = x - fs[o + 3 * k]
        dy = y - fs[o + 3 * k + 1]
        if ti.sqrt(dx * dx + dy * dy) < fs[o + 3 * k + 2]:
            inside = 1
    return inside


@ti.func
def reset_world(w, fs: ti.template(), is_: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()):
    N, M, K, C = ip[I_N], ip[I_M], ip[I_K], ip[I_C]
    key = world_key(is_[ip[O["seed"]] + w], is_[ip[O["world_id"]] + w], is_[ip[O["episode"]] + w], 0)
    lo, hi = ip[I_K_LO], ip[I_K_HI]
    n_zones = lo
    if hi > lo:
        u = uniform(draw_bits(key, R.S_NFZ_COUNT, 0))
        n_zones = lo + ti.min(ti.cast(ti.floor(u * (hi - lo + 1)), ti.i32), hi - lo)
    is_[ip[O["nfz_count"]] + w] = n_zones
    r_min, r_max = fp[FP["nfz_r_min"]], fp[FP["nfz_r_max"]]
    for k in range(K):
        o = ip[O["nfz"]] + (w * K + k) * 3
        if k < n_zones:
            fs[o] = f32(uniform(draw_bits(key, R.S_NFZ_X, k)))
            fs[o + 1] = f32(uniform(draw_bits(key, R.S_NFZ_Y, k)))
            fs[o + 2] = f32(r_min + uniform(draw_bits(key, R.S_NFZ_R, k)) * (r_max - r_min))
        else:
            fs[o] = f32(0.0)
            fs[o + 1] = f32(0.0)
            fs[o + 2] = f32(0.0)
    tries = ip[I_TRIES]
    for i in range(N):
        x = f32(uniform(draw_bits(key, R.S_UAV_X, i * tries)))
        y = f32(uniform(draw_bits(key, R.S_UAV_Y, i * tries)))
        tr = 0
        while tr < tries:
            cx = f32(uniform(draw_bits(key, R.S_UAV_X, i * tries + tr)))
            cy = f32(uniform(draw_bits(key, R.S_UAV_Y, i * tries + tr)))
            if nfz_inside(fs, ip, w, n_zones, cx, cy) == 0:
                x, y = cx, cy
                tr = tries
            tr += 1
        o = ip[O["uav_pos"]] + (w * N + i) * 2
        fs[o] = x
        fs[o + 1] = y
        fs[ip[O["battery_mah"]] + w * N + i] = f32(fp[FP["battery_mah"]])
        fs[ip[O["power_dbm"]] + w * N + i] = f32(fp[FP["power_min_dbm"]])
        bo[ip[O["alive"]] + w * N + i] = u8(1)
    for j in range(M):
        o = ip[O["gp_pos"]] + (w * M + j) * 2
        fs[o] = f32(uniform(draw_bits(key, R.S_GP_X, j)))
        fs[o + 1] = f32(uniform(draw_bits(key, R.S_GP_Y, j)))
        speed = f32(uniform(draw_bits(key, R.S_GP_SPEED, j)) * fp[FP["gp_max_speed"]])
        heading = TWO_PI * uniform(draw_bits(key, R.S_GP_HEADING, j))
        fs[ip[O["gp_speed"]] + w * M + j] = speed
        ov = ip[O["gp_vel"]] + (w * M + j) * 2
        fs[ov] = f32(speed * ti.cos(heading))
        fs[ov + 1] = f32(speed * ti.sin(heading))
    for c in range(C * C):
        is_[ip[O["explore"]] + w * C * C + c] = 0
    for a in range(12):
        fs[ip[O["acc"]] + w * 12 + a] = f32(0.0)
    is_[ip[O["t"]] + w] = 0


@ti.func
def write_obs_state(w, fresh, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()):
    """Observations and global state from the current state; `fresh`: first of an episode."""
    N, M, K, D, S = ip[I_N], ip[I_M], ip[I_K], ip[I_D], ip[I_S]
    n_zones = is_[ip[O["nfz_count"]] + w]
    t_frac = f32(ti.cast(is_[ip[O["t"]] + w], ti.f64) / ti.cast(ip[I_MAX_STEPS], ti.f64))
    p_lo, p_hi, cap = fp[FP["power_min_dbm"]], fp[FP["power_max_dbm"]], fp[FP["battery_mah"]]
    o_pos, o_gp, o_nfz = ip[O["uav_pos"]] + w * N * 2, ip[O["gp_pos"]] + w * M * 2, ip[O["nfz"]] + w * K * 3
    o_alive, o_cov = ip[O["alive"]] + w * N, ip[O["covered"]] + w * M
    o_taken = ip[O["scratch_taken"]] + w * K
    n_slots = ip[I_OBS_NFZ]
    for i in range(N):
        ob = ip[O["obs"]] + (w * N + i) * D
        if bo[o_alive + i] == 0:
            for d in range(D):
                fo[ob + d] = f32(0.0)
        else:
            x, y = fs[o_pos + 2 * i], fs[o_pos + 2 * i + 1]
            fo[ob] = x
            fo[ob + 1] = y
            fo[ob + 2] = f32(fs[ip[O["battery_mah"]] + w * N + i] / cap)
            fo[ob + 3] = f32((fs[ip[O["power_dbm"]] + w * N + i] - p_lo) / (p_hi - p_lo))
            fo[ob + 4] = t_frac
            for j in range(M):
                fo[ob + 5 + 2 * j] = fs[o_gp + 2 * j] - x
                fo[ob + 6 + 2 * j] = fs[o_gp + 2 * j + 1] - y
                fo[ob + 5 + 2 * M + j] = f32(0.0 if fresh else ti.cast(bo[o_cov + j], ti.f64))
            base = ob + 5 + 3 * M
            slot = 0
            for k in range(N):
                if k != i:
                    fo[base + 2 * slot] = fs[o_pos + 2 * k] - x
                    fo[base + 2 * slot + 1] = fs[o_pos + 2 * k + 1] - y
                    fo[base + 2 * (N - 1) + slot] = f32(bo[o_alive + k])
                    slot += 1
            base = ob + 5 + 3 * M + 3 * (N - 1)
            for k in range(n_zones):
                is_[o_taken + k] = 0
            for s in range(n_slots):
                best = -1
                best_edge = INF
                for k in range(n_zones):
                    if is_[o_taken + k] == 0:
                        dx = fs[o_nfz + 3 * k] - x
                        dy = fs[o_nfz + 3 * k + 1] - y
                        edge = ti.sqrt(ti.cast(dx, ti.f64) ** 2 + ti.cast(dy, ti.f64) ** 2) - fs[o_nfz + 3 * k + 2]
                        if edge < best_edge:
                            best_edge = edge
                            best = k
                if best >= 0:
                    is_[o_taken + best] = 1
                    fo[base + 4 * s] = fs[o_nfz + 3 * best] - x
                    fo[base + 4 * s + 1] = fs[o_nfz + 3 * best + 1] - y
                    fo[base + 4 * s + 2] = fs[o_nfz + 3 * best + 2]
                    fo[base + 4 * s + 3] = f32(1.0)
                else:
                    for e in range(4):
                        fo[base + 4 * s + e] = f32(0.0)
    so = ip[O["state"]] + w * S
    for a in range(2 * N):
        fo[so + a] = fs[o_pos + a]
    for a in range(2 * M):
        fo[so + 2 * N + a] = fs[o_gp + a]
    for a in range(3 * K):
        fo[so + 2 * N + 2 * M + a] = fs[o_nfz + a]
    base = so + 2 * N + 2 * M + 3 * K
    for j in range(M):
        fo[base + j] = f32(0.0 if fresh else ti.cast(bo[o_cov + j], ti.f64))
    base += M
    for i in range(N):
        fo[base + i] = f32(fs[ip[O["battery_mah"]] + w * N + i] / cap)
        fo[base + N + i] = f32(bo[o_alive + i])
    base += 2 * N
    for k in range(K):
        fo[base + k] = f32(1.0 if k < n_zones else 0.0)
    fo[base + K] = t_frac


@ti.func
def move_uavs(w, act: ti.template(), fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template(), n_zones):
    """Movement, power, energy, NFZ test. Returns (alive0, inside, hovering, energy_mah)."""
    N = ip[I_N]
    mode = ip[I_MODE]
    mm, scale = fp[FP["move_max"]], fp[FP["uav_speed_scale"]]
    p_lo, p_hi, area = fp[FP["power_min_dbm"]], fp[FP["power_max_dbm"]], fp[FP["area_m"]]
    n_alive0, n_inside, n_hover = 0, 0, 0
    energy = 0.0
    for i in range(N):
        wi = w * N + i
        active = 0
        o = ip[O["uav_pos"]] + 2 * wi
        if bo[ip[O["alive"]] + wi] != 0:
            n_alive0 += 1
            ax = ti.min(ti.max(ti.cast(act[w, i, 0], ti.f64), -mm), mm)
            ay = ti.min(ti.max(ti.cast(act[w, i, 1], ti.f64), -mm), mm)
            power = f32(ti.min(ti.max(ti.cast(act[w, i, 2], ti.f64), p_lo), p_hi))
            px, py = fs[o], fs[o + 1]
            qx = f32(ti.min(ti.max(px + scale * ax, 0.0), 1.0))
            qy = f32(ti.min(ti.max(py + scale * ay, 0.0), 1.0))
            if mode == MODE_BLOCK and nfz_inside(fs, ip, w, n_zones, qx, qy) == 1:
                qx, qy = px, py
            dx = ti.cast(qx, ti.f64) - px
            dy = ti.cast(qy, ti.f64) - py
            moved = ti.sqrt(dx * dx + dy * dy)
            e = (fp[FP["e_hover_mah"]] + fp[FP["k_move_mah_per_m"]] * (moved * area)
                 + fp[FP["k_comm_mah_per_w"]] * (10.0 ** (ti.cast(power, ti.f64) / 10.0) / 1000.0))
            energy += e
            ob = ip[O["battery_mah"]] + wi
            fs[ob] = f32(ti.max(ti.cast(fs[ob], ti.f64) - e, 0.0))
            fs[o] = qx
            fs[o + 1] = qy
            fs[ip[O["power_dbm"]] + wi] = power
            fo[ip[O["power_out"]] + wi] = power
            if moved < fp[FP["hover_eps"]]:
                n_hover += 1
            inside = nfz_inside(fs, ip, w, n_zones, qx, qy)
            n_inside += inside
            active = 1
            if mode == MODE_DESTROY and inside == 1:
                active = 0
        else:
            fs[ip[O["power_dbm"]] + wi] = f32(0.0)
            fo[ip[O["power_out"]] + wi] = f32(0.0)
        is_[ip[O["scratch_active"]] + wi] = active
    return n_alive0, n_inside, n_hover, energy


@ti.func
def move_gps(w, key, fs: ti.template(), fp: ti.template(), ip: ti.template()):
    M = ip[I_M]
    turn_prob = fp[FP["gp_turn_prob"]]
    for j in range(M):
        o = ip[O["gp_pos"]] + (w * M + j) * 2
        ov = ip[O["gp_vel"]] + (w * M + j) * 2
        vx, vy = fs[ov], fs[ov + 1]
        if uniform(draw_bits(key, R.S_GP_TURN, j)) < turn_prob:
            heading = TWO_PI * uniform(draw_bits(key, R.S_GP_TURN_HEADING, j))
            speed = ti.cast(fs[ip[O["gp_speed"]] + w * M + j], ti.f64)
            vx = f32(speed * ti.cos(heading))
            vy = f32(speed * ti.sin(heading))
        x = ti.cast(fs[o], ti.f64) + vx
        y = ti.cast(fs[o + 1], ti.f64) + vy
        if x < 0.0:
            x = -x
            vx = -vx
        if x > 1.0:
            x = 2.0 - x
            vx = -vx
        if y < 0.0:
            y = -y
            vy = -vy
        if y > 1.0:
            y = 2.0 - y
            vy = -vy
        fs[o] = f32(x)
        fs[o + 1] = f32(y)
        fs[ov] = vx
        fs[ov + 1] = vy


@ti.func
def air_ground_links(w, key, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()):
    """UAV-GP links. Returns (r_dist, r_comm, coverage, active UAVs)."""
    N, M = ip[I_N], ip[I_M]
    area, alt = fp[FP["area_m"]], fp[FP["uav_altitude_m"]]
    fspl_c, sigma, g_ant = fp[FP["fspl_const_db"]], fp[FP["sigma_ag_db"]], fp[FP["g_ant_db"]]
    th, sc, thr = fp[FP["rssi_th_dbm"]], fp[FP["rssi_scale_db"]], fp[FP["link_threshold"]]
    o_pos, o_gp = ip[O["uav_pos"]] + w * N * 2, ip[O["gp_pos"]] + w * M * 2
    o_act = ip[O["scratch_active"]] + w * N
    n_active = 0
    for i in range(N):
        n_active += is_[o_act + i]
    dist_sum, comm_sum, n_covered = 0.0, 0.0, 0
    for j in range(M):
        gx, gy = fs[o_gp + 2 * j], fs[o_gp + 2 * j + 1]
        best_p, min_h = 0.0, INF
        covered = 0
        for i in range(N):
            p = 0.0
            est = 0
            if is_[o_act + i] == 1:
                dx = ti.cast(fs[o_pos + 2 * i], ti.f64) - gx
                dy = ti.cast(fs[o_pos + 2 * i + 1], ti.f64) - gy
                h = ti.sqrt(dx * dx + dy * dy) * area
                d2 = ti.max(h * h + alt * alt, 1.0)
                item = i * M + j
                loss = (fspl_rayleigh_db(d2, fspl_c, key, R.S_FADE_AG, item)
                        + shadowing_db(key, R.S_SHADOW_AG, item, sigma))
                rssi = fs[ip[O["power_dbm"]] + w * N + i] + g_ant - loss
                p = link_prob(rssi, th, sc)
                if p >= thr:
                    est = 1
                    covered = 1
                best_p = ti.max(best_p, p)
                min_h = ti.min(min_h, h)
            fo[ip[O["p_ug"]] + (w * N + i) * M + j] = f32(p)
            bo[ip[O["link_ug"]] + (w * N + i) * M + j] = u8(est)
        bo[ip[O["covered"]] + w * M + j] = u8(covered)
        n_covered += covered
        dist_sum += min_h
        comm_sum += best_p
    r_dist, r_comm = 0.0, 0.0
    if n_active > 0:
        d_safe, d_max = fp[FP["d_safe_ag_m"]], fp[FP["d_max_ag_m"]]
        r_dist = ti.min(ti.max((d_max - dist_sum / M) / (d_max - d_safe), 0.0), 1.0)
        r_comm = comm_sum / M
    return r_dist, r_comm, ti.cast(n_covered, ti.f64) / M


@ti.func
def air_air_links(w, key, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()) -> ti.f64:
    """UAV-UAV links (weaker direction counts). Returns r_uav."""
    N = ip[I_N]
    area, fspl_c, sigma, g_ant = fp[FP["area_m"]], fp[FP["fspl_const_db"]], fp[FP["sigma_aa_db"]], fp[FP["g_ant_db"]]
    th, sc, thr = fp[FP["rssi_th_dbm"]], fp[FP["rssi_scale_db"]], fp[FP["link_threshold"]]
    d_safe, d_max = fp[FP["d_safe_uu_m"]], fp[FP["d_max_uu_m"]]
    o_pos, o_act, o_pow = ip[O["uav_pos"]] + w * N * 2, ip[O["scratch_active"]] + w * N, ip[O["power_dbm"]] + w * N
    o_p, o_l = ip[O["p_uu"]] + w * N * N, ip[O["link_uu"]] + w * N * N
    for a in range(N * N):
        fo[o_p + a] = f32(0.0)
        bo[o_l + a] = u8(0)
    pair_sum = 0.0
    n_pairs = 0
    for i in range(N):
        for j in range(i + 1, N):
            if is_[o_act + i] == 1 and is_[o_act + j] == 1:
                dx = ti.cast(fs[o_pos + 2 * i], ti.f64) - fs[o_pos + 2 * j]
                dy = ti.cast(fs[o_pos + 2 * i + 1], ti.f64) - fs[o_pos + 2 * j + 1]
                h = ti.sqrt(dx * dx + dy * dy) * area
                d = ti.max(h, 1.0)
                ij, ji = i * N + j, j * N + i
                rssi_ij = fs[o_pow + i] + g_ant - (
                    fspl_rayleigh_db(d * d, fspl_c, key, R.S_FADE_AA, ij)
                    + shadowing_db(key, R.S_SHADOW_AA, ij, sigma))
                rssi_ji = fs[o_pow + j] + g_ant - (
                    fspl_rayleigh_db(d * d, fspl_c, key, R.S_FADE_AA, ji)
                    + shadowing_db(key, R.S_SHADOW_AA, ji, sigma))
                p = ti.min(link_prob(rssi_ij, th, sc), link_prob(rssi_ji, th, sc))
                fo[o_p + ij] = f32(p)
                fo[o_p + ji] = f32(p)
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
    o_act, o_lab = ip[O["scratch_active"]] + w * N, ip[O["scratch_label"]] + w * N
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


@ti.func
def explore_reward(w, fs: ti.template(), is_: ti.template(), ip: ti.template()) -> ti.f64:
    N, C = ip[I_N], ip[I_C]
    o_pos, o_act, o_ex = ip[O["uav_pos"]] + w * N * 2, ip[O["scratch_active"]] + w * N, ip[O["explore"]] + w * C * C
    for i in range(N):
        if is_[o_act + i] == 1:
            is_[o_ex + cell_of(fs[o_pos + 2 * i], fs[o_pos + 2 * i + 1], C)] += 1
    total = 0.0
    for i in range(N):
        if is_[o_act + i] == 1:
            total += 1.0 / ti.sqrt(ti.cast(is_[o_ex + cell_of(fs[o_pos + 2 * i], fs[o_pos + 2 * i + 1], C)], ti.f64))
    return total / N


@ti.func
def cell_of(x, y, C) -> ti.i32:
    cx = ti.min(ti.cast(ti.floor(ti.cast(x, ti.f64) * C), ti.i32), C - 1)
    cy = ti.min(ti.cast(ti.floor(ti.cast(y, ti.f64) * C), ti.i32), C - 1)
    return cx * C + cy


@ti.func
def step_world(w, act: ti.template(), fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()):
    N = ip[I_N]
    t = is_[ip[O["t"]] + w]
    key = world_key(is_[ip[O["seed"]] + w], is_[ip[O["world_id"]] + w], is_[ip[O["episode"]] + w], t + 1)
    n_zones = is_[ip[O["nfz_count"]] + w]

    n_alive0, n_inside, n_hover, energy = move_uavs(w, act, fs, is_, fo, bo, fp, ip, n_zones)
    move_gps(w, key, fs, fp, ip)
    r_dist, r_comm, coverage = air_ground_links(w, key, fs, is_, fo, bo, fp, ip)
    r_uav = air_air_links(w, key, fs, is_, fo, bo, fp, ip)
    conn = relay_connectivity(w, is_, bo, ip)
    r_explore = explore_reward(w, fs, is_, ip)
    p_energy = energy / N / (fp[FP["battery_mah"]] / ip[I_MAX_STEPS])
    denom = ti.cast(ti.max(n_alive0, 1), ti.f64)
    p_nfz = n_inside / denom
    p_hover = n_hover / denom
    reward = (fp[FP["w_dist"]] * r_dist + fp[FP["w_comm"]] * r_comm + fp[FP["w_explore"]] * r_explore
              - fp[FP["w_energy"]] * p_energy - fp[FP["w_nfz"]] * p_nfz - fp[FP["w_hover"]] * p_hover
              + fp[FP["w_uav"]] * r_uav)

    # termination
    live = 0
    for i in range(N):
        wi = w * N + i
        alive = 0
        if is_[ip[O["scratch_active"]] + wi] == 1 and fs[ip[O["battery_mah"]] + wi] > 0.0:
            alive = 1
        live += alive
        bo[ip[O["alive"]] + wi] = u8(alive)
        bo[ip[O["alive_out"]] + wi] = u8(alive)
        bo[ip[O["terminated"]] + wi] = u8(1 - alive)
    t += 1
    is_[ip[O["t"]] + w] = t
    truncated = 0
    if t >= ip[I_MAX_STEPS] and live > 0:
        truncated = 1
    done = 0
    if live == 0 or truncated == 1:
        done = 1
    bo[ip[O["truncated"]] + w] = u8(truncated)
    bo[ip[O["done"]] + w] = u8(done)

    # outputs and accumulators
    terms = ti.Vector([reward, r_dist, r_comm, r_explore, p_energy, p_nfz, p_hover, r_uav,
                       coverage, conn, energy, ti.cast(n_inside, ti.f64)])
    fo[ip[O["reward"]] + w] = f32(reward)
    fo[ip[O["r_dist"]] + w] = f32(r_dist)
    fo[ip[O["r_comm"]] + w] = f32(r_comm)
    fo[ip[O["r_explore"]] + w] = f32(r_explore)
    fo[ip[O["p_energy"]] + w] = f32(p_energy)
    fo[ip[O["p_nfz"]] + w] = f32(p_nfz)
    fo[ip[O["p_hover"]] + w] = f32(p_hover)
    fo[ip[O["r_uav"]] + w] = f32(r_uav)
    fo[ip[O["coverage"]] + w] = f32(coverage)
    fo[ip[O["connectivity"]] + w] = f32(conn)
    fo[ip[O["energy_mah"]] + w] = f32(energy)
    is_[ip[O["live_uavs"]] + w] = live
    is_[ip[O["nfz_violations"]] + w] = n_inside
    o_acc = ip[O["acc"]] + w * 12
    for a in ti.static(range(12)):
        fs[o_acc + a] = f32(ti.cast(fs[o_acc + a], ti.f64) + ti.cast(f32(terms[a]), ti.f64))

    write_obs_state(w, 0, fs, is_, fo, bo, fp, ip)
    if done == 1:
        finish_episode(w, t, fs, is_, fo, ip)
        is_[ip[O["episode"]] + w] += 1
        reset_world(w, fs, is_, bo, fp, ip)
        write_obs_state(w, 1, fs, is_, fo, bo, fp, ip)


@ti.func
def finish_episode(w, length, fs: ti.template(), is_: ti.template(), fo: ti.template(), ip: ti.template()):
    """Keep the finished episode's last observation, state and totals."""
    N, D, S = ip[I_N], ip[I_D], ip[I_S]
    for a in range(N * D):
        fo[ip[O["final_obs"]] + w * N * D + a] = fo[ip[O["obs"]] + w * N * D + a]
    for a in range(S):
        fo[ip[O["final_state"]] + w * S + a] = fo[ip[O["state"]] + w * S + a]
    o_acc = ip[O["acc"]] + w * 12
    fo[ip[O["episode_return"]] + w] = fs[o_acc]
    for k in range(7):
        fo[ip[O["episode_terms"]] + w * 7 + k] = fs[o_acc + 1 + k]
    n = ti.cast(length, ti.f64)
    fo[ip[O["episode_coverage"]] + w] = f32(fs[o_acc + 8] / n)
    fo[ip[O["episode_connectivity"]] + w] = f32(fs[o_acc + 9] / n)
    fo[ip[O["episode_energy_mah"]] + w] = fs[o_acc + 10]
    fo[ip[O["episode_nfz_violations"]] + w] = fs[o_acc + 11]
    is_[ip[O["episode_length"]] + w] = length


@ti.kernel
def count_non_finite(act: ti.types.ndarray(), flag: ti.types.ndarray()):
    """flag[0] = number of non-finite action values (NaN or inf); serial, it is cheap."""
    flag[0] = 0
    ti.loop_config(serialize=True)
    for w in range(act.shape[0]):
        for i in range(act.shape[1]):
            for k in range(3):
                v = act[w, i, k]
                if not (ti.abs(v) <= 3.0e38):  # false for NaN and +-inf
                    flag[0] += 1


@ti.kernel
def reset_kernel(fs: ti.types.ndarray(), is_: ti.types.ndarray(), fo: ti.types.ndarray(),
                 bo: ti.types.ndarray(), fp: ti.types.ndarray(), ip: ti.types.ndarray(),
                 serial: ti.template()):
    """Reset every world (episode counters already set by the caller)."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for w in range(ip[IP["W"]]):
        reset_world(w, fs, is_, bo, fp, ip)
        write_obs_state(w, 1, fs, is_, fo, bo, fp, ip)


@ti.kernel
def step_kernel(act: ti.types.ndarray(), fs: ti.types.ndarray(), is_: ti.types.ndarray(),
                fo: ti.types.ndarray(), bo: ti.types.ndarray(), fp: ti.types.ndarray(),
                ip: ti.types.ndarray(), serial: ti.template()):
    """One step of every world, with same-step autoreset of finished ones."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for w in range(ip[IP["W"]]):
        step_world(w, act, fs, is_, fo, bo, fp, ip)
