"""Reset and step of one world as Taichi functions, and the two kernels over W worlds.

Follows docs/model-notes.md line by line (twin: `tirelay/reference.py`). Each world is
stepped serially by one thread; worlds run in parallel. Dimensions and offsets come from
the int block `ip`, float parameters from `fp` (see `layout.py`), so one compiled kernel
serves every config.
"""

from tirelay import rng as R
from tirelay.kernels.layout import FP, IP
from tirelay.kernels.links import air_air_links, air_ground_links, relay_connectivity
from tirelay.kernels.regions import (ALT_ACTION, COCHANNEL, I_A, I_ALT_MODE, I_C, I_D, I_DS, I_INTERFERENCE, I_K,
                                     I_K_HI, I_K_LO, I_M, I_MAX_STEPS, I_MODE, I_N, I_N_CHANNELS, I_OBS_NFZ, I_TRIES,
                                     INF, MODE_BLOCK, MODE_DESTROY, OBS_AT, STATE_AT, O, f32, fpv, u8)
from tirelay.kernels.rng import TWO_PI, draw_bits, uniform, world_key
from tirelay.kernels.runtime import ti
from tirelay.spec import (ACC_ALTITUDE, ACC_CONNECTIVITY, ACC_COVERAGE, ACC_ENERGY, ACC_NFZ, ACC_P_LOS, ACC_RETURN,
                          ACC_TERMS, N_ACC, N_TERMS)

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
    r_min, r_max = fpv(fp, FP["nfz_r_min"]), fpv(fp, FP["nfz_r_max"])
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
        fs[ip[O["uav_alt"]] + w * N + i] = f32(fpv(fp, FP["uav_altitude_m"]))
        fs[ip[O["battery_mah"]] + w * N + i] = f32(fpv(fp, FP["battery_mah"]))
        fs[ip[O["power_dbm"]] + w * N + i] = f32(fpv(fp, FP["power_min_dbm"]))
        bo[ip[O["alive"]] + w * N + i] = u8(1)
    for j in range(M):
        o = ip[O["gp_pos"]] + (w * M + j) * 2
        fs[o] = f32(uniform(draw_bits(key, R.S_GP_X, j)))
        fs[o + 1] = f32(uniform(draw_bits(key, R.S_GP_Y, j)))
        speed = f32(uniform(draw_bits(key, R.S_GP_SPEED, j)) * fpv(fp, FP["gp_max_speed"]))
        heading = TWO_PI * uniform(draw_bits(key, R.S_GP_HEADING, j))
        fs[ip[O["gp_speed"]] + w * M + j] = speed
        ov = ip[O["gp_vel"]] + (w * M + j) * 2
        fs[ov] = f32(speed * ti.cos(heading))
        fs[ov + 1] = f32(speed * ti.sin(heading))
    for c in range(C * C):
        is_[ip[O["explore"]] + w * C * C + c] = 0
    for a in range(N_ACC):
        fs[ip[O["acc"]] + w * N_ACC + a] = f32(0.0)
    is_[ip[O["t"]] + w] = 0


@ti.func
def write_obs_state(w, fresh, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template()):
    """Observations and global state from the current state; `fresh`: first of an episode."""
    N, M, K, D, DS = ip[I_N], ip[I_M], ip[I_K], ip[I_D], ip[I_DS]
    n_zones = is_[ip[O["nfz_count"]] + w]
    t_frac = f32(ti.cast(is_[ip[O["t"]] + w], ti.f64) / ti.cast(ip[I_MAX_STEPS], ti.f64))
    p_lo, p_hi, cap = fpv(fp, FP["power_min_dbm"]), fpv(fp, FP["power_max_dbm"]), fpv(fp, FP["battery_mah"])
    o_pos, o_gp, o_nfz = ip[O["uav_pos"]] + w * N * 2, ip[O["gp_pos"]] + w * M * 2, ip[O["nfz"]] + w * K * 3
    o_alive, o_cov = ip[O["alive"]] + w * N, ip[O["covered"]] + w * M
    o_taken = ip[O["scratch_taken"]] + w * K
    n_slots = ip[I_OBS_NFZ]
    alt_ctl, o_alt = ip[I_ALT_MODE] == ALT_ACTION, ip[O["uav_alt"]] + w * N
    alt_lo, alt_span = fpv(fp, FP["alt_min_m"]), fpv(fp, FP["alt_max_m"]) - fpv(fp, FP["alt_min_m"])
    cochannel, nc = ip[I_INTERFERENCE] == COCHANNEL, ip[I_N_CHANNELS]
    o_pow = ip[O["power_dbm"]] + w * N
    for i in range(N):
        ob = ip[O["obs"]] + (w * N + i) * D
        if bo[o_alive + i] == 0:
            for d in range(D):
                fo[ob + d] = f32(0.0)
        else:
            x, y = fs[o_pos + 2 * i], fs[o_pos + 2 * i + 1]
            fo[ob + ip[OBS_AT["own_pos"]]] = x
            fo[ob + ip[OBS_AT["own_pos"]] + 1] = y
            fo[ob + ip[OBS_AT["own_battery"]]] = f32(fs[ip[O["battery_mah"]] + w * N + i] / cap)
            fo[ob + ip[OBS_AT["own_power"]]] = f32((fs[o_pow + i] - p_lo) / (p_hi - p_lo))
            fo[ob + ip[OBS_AT["time"]]] = t_frac
            if alt_ctl:
                fo[ob + ip[OBS_AT["own_alt"]]] = f32((ti.cast(fs[o_alt + i], ti.f64) - alt_lo) / alt_span)
            if cochannel:  # docs/model.md §14
                fo[ob + ip[OBS_AT["own_channel"]]] = f32(ti.cast(i % nc, ti.f64) / nc)
            o_rel, o_seen = ob + ip[OBS_AT["gp_rel"]], ob + ip[OBS_AT["gp_covered"]]
            for j in range(M):
                fo[o_rel + 2 * j] = fs[o_gp + 2 * j] - x
                fo[o_rel + 2 * j + 1] = fs[o_gp + 2 * j + 1] - y
                fo[o_seen + j] = f32(0.0 if fresh else ti.cast(bo[o_cov + j], ti.f64))
            o_rel, o_flag = ob + ip[OBS_AT["uav_rel"]], ob + ip[OBS_AT["uav_alive"]]
            slot = 0
            for k in range(N):
                if k != i:
                    fo[o_rel + 2 * slot] = fs[o_pos + 2 * k] - x
                    fo[o_rel + 2 * slot + 1] = fs[o_pos + 2 * k + 1] - y
                    fo[o_flag + slot] = f32(bo[o_alive + k])
                    if alt_ctl:
                        dz = ti.cast(fs[o_alt + k], ti.f64) - fs[o_alt + i]
                        fo[ob + ip[OBS_AT["uav_rel_alt"]] + slot] = f32(dz / alt_span)
                    if cochannel:
                        fo[ob + ip[OBS_AT["uav_power"]] + slot] = f32((fs[o_pow + k] - p_lo) / (p_hi - p_lo))
                        fo[ob + ip[OBS_AT["uav_same_channel"]] + slot] = f32(1.0 if k % nc == i % nc else 0.0)
                    slot += 1
            base = ob + ip[OBS_AT["nfz"]]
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
    so = ip[O["state"]] + w * DS
    for a in range(2 * N):
        fo[so + ip[STATE_AT["uav_pos"]] + a] = fs[o_pos + a]
    if alt_ctl:
        for i in range(N):
            fo[so + ip[STATE_AT["uav_alt"]] + i] = f32((ti.cast(fs[o_alt + i], ti.f64) - alt_lo) / alt_span)
    for a in range(2 * M):
        fo[so + ip[STATE_AT["gp_pos"]] + a] = fs[o_gp + a]
    for a in range(3 * K):
        fo[so + ip[STATE_AT["nfz"]] + a] = fs[o_nfz + a]
    for j in range(M):
        fo[so + ip[STATE_AT["gp_covered"]] + j] = f32(0.0 if fresh else ti.cast(bo[o_cov + j], ti.f64))
    for i in range(N):
        fo[so + ip[STATE_AT["battery"]] + i] = f32(fs[ip[O["battery_mah"]] + w * N + i] / cap)
        fo[so + ip[STATE_AT["alive"]] + i] = f32(bo[o_alive + i])
    for k in range(K):
        fo[so + ip[STATE_AT["nfz_present"]] + k] = f32(1.0 if k < n_zones else 0.0)
    fo[so + ip[STATE_AT["time"]]] = t_frac
    if cochannel:
        for i in range(N):
            fo[so + ip[STATE_AT["uav_power"]] + i] = f32((fs[o_pow + i] - p_lo) / (p_hi - p_lo))
            fo[so + ip[STATE_AT["uav_channel"]] + i] = f32(ti.cast(i % nc, ti.f64) / nc)


@ti.func
def move_uavs(w, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(), fp: ti.template(), ip: ti.template(), n_zones):
    """Movement, power, energy, NFZ test. Returns (alive0, inside, hovering, energy_mah, mean altitude of
    the UAVs still flying)."""
    N = ip[I_N]
    mode = ip[I_MODE]
    mm, scale = fpv(fp, FP["move_max"]), fpv(fp, FP["uav_speed_scale"])
    p_lo, p_hi, area = fpv(fp, FP["power_min_dbm"]), fpv(fp, FP["power_max_dbm"]), fpv(fp, FP["area_m"])
    alt_ctl = ip[I_ALT_MODE] == ALT_ACTION
    climb, alt_lo, alt_hi = fpv(fp, FP["climb_max_m"]), fpv(fp, FP["alt_min_m"]), fpv(fp, FP["alt_max_m"])
    n_alive0, n_inside, n_hover, n_active = 0, 0, 0, 0
    energy, alt_sum = 0.0, 0.0
    for i in range(N):
        wi = w * N + i
        active = 0
        o = ip[O["uav_pos"]] + 2 * wi
        if bo[ip[O["alive"]] + wi] != 0:
            n_alive0 += 1
            oa = ip[O["act"]] + wi * ip[I_A]  # the actions, copied into the float buffer by the env
            ax = ti.min(ti.max(ti.cast(fs[oa], ti.f64), -mm), mm)
            ay = ti.min(ti.max(ti.cast(fs[oa + 1], ti.f64), -mm), mm)
            power = f32(ti.min(ti.max(ti.cast(fs[oa + 2], ti.f64), p_lo), p_hi))
            px, py = fs[o], fs[o + 1]
            qx = f32(ti.min(ti.max(px + scale * ax, 0.0), 1.0))
            qy = f32(ti.min(ti.max(py + scale * ay, 0.0), 1.0))
            o_alt = ip[O["uav_alt"]] + wi
            h_old = fs[o_alt]
            h_new = h_old
            if alt_ctl:  # the climb goes with the move (docs/model.md §13)
                az = ti.min(ti.max(ti.cast(fs[oa + 3], ti.f64), -1.0), 1.0)
                h_new = f32(ti.min(ti.max(h_old + climb * az, alt_lo), alt_hi))
            if mode == MODE_BLOCK and nfz_inside(fs, ip, w, n_zones, qx, qy) == 1:
                qx, qy = px, py
                h_new = h_old
            dx = ti.cast(qx, ti.f64) - px
            dy = ti.cast(qy, ti.f64) - py
            moved = ti.sqrt(dx * dx + dy * dy)
            climbed = ti.max(ti.cast(h_new, ti.f64) - h_old, 0.0)
            e = (fpv(fp, FP["e_hover_mah"]) + fpv(fp, FP["k_move_mah_per_m"]) * (moved * area)
                 + fpv(fp, FP["k_climb_mah_per_m"]) * climbed
                 + fpv(fp, FP["k_comm_mah_per_w"]) * (10.0 ** (ti.cast(power, ti.f64) / 10.0) / 1000.0))
            fs[o_alt] = h_new
            energy += e
            ob = ip[O["battery_mah"]] + wi
            fs[ob] = f32(ti.max(ti.cast(fs[ob], ti.f64) - e, 0.0))
            fs[o] = qx
            fs[o + 1] = qy
            fs[ip[O["power_dbm"]] + wi] = power
            fo[ip[O["power_out"]] + wi] = power
            if moved < fpv(fp, FP["hover_eps"]):
                n_hover += 1
            inside = nfz_inside(fs, ip, w, n_zones, qx, qy)
            n_inside += inside
            active = 1
            if mode == MODE_DESTROY and inside == 1:
                active = 0
            if active == 1:
                n_active += 1
                alt_sum += ti.cast(h_new, ti.f64) if alt_ctl else fpv(fp, FP["uav_altitude_m"])
        else:
            fs[ip[O["power_dbm"]] + wi] = f32(0.0)
            fo[ip[O["power_out"]] + wi] = f32(0.0)
        is_[ip[O["scratch_active"]] + wi] = active
    altitude = 0.0
    if n_active > 0:
        altitude = alt_sum / n_active
    return n_alive0, n_inside, n_hover, energy, altitude


@ti.func
def move_gps(w, key, fs: ti.template(), fp: ti.template(), ip: ti.template()):
    M = ip[I_M]
    turn_prob = fpv(fp, FP["gp_turn_prob"])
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


# Phases of a step, for `tirelay bench env --profile`: a step compiled with only some of them
# (a compile-time mask) times what the others cost. The env always runs ALL_PHASES.
PH_MOVE, PH_GPS, PH_AIR_GROUND, PH_AIR_AIR, PH_CONNECTIVITY, PH_REWARD, PH_OBS, PH_RESET = (1 << k for k in range(8))
ALL_PHASES = (1 << 8) - 1


@ti.func
def step_world(w, fs: ti.template(), is_: ti.template(), fo: ti.template(), bo: ti.template(),
               fp: ti.template(), ip: ti.template(), phases: ti.template()):
    N = ip[I_N]
    t = is_[ip[O["t"]] + w]
    key = world_key(is_[ip[O["seed"]] + w], is_[ip[O["world_id"]] + w], is_[ip[O["episode"]] + w], t + 1)
    n_zones = is_[ip[O["nfz_count"]] + w]

    n_alive0, n_inside, n_hover, energy, altitude = 0, 0, 0, 0.0, 0.0
    r_dist, r_comm, coverage, p_los, r_uav, conn, r_explore = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    sinr, limited = 0.0, 0.0
    if ti.static(phases & PH_MOVE):
        n_alive0, n_inside, n_hover, energy, altitude = move_uavs(w, fs, is_, fo, bo, fp, ip, n_zones)
    if ti.static(phases & PH_GPS):
        move_gps(w, key, fs, fp, ip)
    if ti.static(phases & PH_AIR_GROUND):
        r_dist, r_comm, coverage, p_los, sinr, limited = air_ground_links(w, key, fs, is_, fo, bo, fp, ip)
    if ti.static(phases & PH_AIR_AIR):
        r_uav = air_air_links(w, key, fs, is_, fo, bo, fp, ip)
    if ti.static(phases & PH_CONNECTIVITY):
        conn = relay_connectivity(w, is_, bo, ip)
    if ti.static(phases & PH_REWARD):
        r_explore = explore_reward(w, fs, is_, ip)
    p_energy = energy / N / (fpv(fp, FP["battery_mah"]) / ip[I_MAX_STEPS])
    denom = ti.cast(ti.max(n_alive0, 1), ti.f64)
    p_nfz = n_inside / denom
    p_hover = n_hover / denom
    reward = (fpv(fp, FP["w_dist"]) * r_dist + fpv(fp, FP["w_comm"]) * r_comm + fpv(fp, FP["w_explore"]) * r_explore
              - fpv(fp, FP["w_energy"]) * p_energy - fpv(fp, FP["w_nfz"]) * p_nfz - fpv(fp, FP["w_hover"]) * p_hover
              + fpv(fp, FP["w_uav"]) * r_uav)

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
                       coverage, conn, energy, ti.cast(n_inside, ti.f64), altitude, p_los])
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
    fo[ip[O["altitude_m"]] + w] = f32(altitude)
    fo[ip[O["p_los"]] + w] = f32(p_los)
    fo[ip[O["sinr_db"]] + w] = f32(sinr)
    fo[ip[O["interference_limited"]] + w] = f32(limited)
    is_[ip[O["live_uavs"]] + w] = live
    is_[ip[O["nfz_violations"]] + w] = n_inside
    o_acc = ip[O["acc"]] + w * N_ACC
    for a in ti.static(range(N_ACC)):
        fs[o_acc + a] = f32(ti.cast(fs[o_acc + a], ti.f64) + ti.cast(f32(terms[a]), ti.f64))

    if ti.static(phases & PH_OBS):
        write_obs_state(w, 0, fs, is_, fo, bo, fp, ip)
    if ti.static(phases & PH_RESET):
        if done == 1:
            finish_episode(w, t, fs, is_, fo, ip)
            is_[ip[O["episode"]] + w] += 1
            reset_world(w, fs, is_, bo, fp, ip)
            write_obs_state(w, 1, fs, is_, fo, bo, fp, ip)


@ti.func
def finish_episode(w, length, fs: ti.template(), is_: ti.template(), fo: ti.template(), ip: ti.template()):
    """Keep the finished episode's last observation, state and totals."""
    N, D, DS = ip[I_N], ip[I_D], ip[I_DS]
    for a in range(N * D):
        fo[ip[O["final_obs"]] + w * N * D + a] = fo[ip[O["obs"]] + w * N * D + a]
    for a in range(DS):
        fo[ip[O["final_state"]] + w * DS + a] = fo[ip[O["state"]] + w * DS + a]
    o_acc = ip[O["acc"]] + w * N_ACC
    fo[ip[O["episode_return"]] + w] = fs[o_acc + ACC_RETURN]
    for k in range(N_TERMS):
        fo[ip[O["episode_terms"]] + w * N_TERMS + k] = fs[o_acc + ACC_TERMS + k]
    n = ti.cast(length, ti.f64)
    fo[ip[O["episode_coverage"]] + w] = f32(fs[o_acc + ACC_COVERAGE] / n)
    fo[ip[O["episode_connectivity"]] + w] = f32(fs[o_acc + ACC_CONNECTIVITY] / n)
    fo[ip[O["episode_energy_mah"]] + w] = fs[o_acc + ACC_ENERGY]
    fo[ip[O["episode_nfz_violations"]] + w] = fs[o_acc + ACC_NFZ]
    fo[ip[O["episode_altitude_m"]] + w] = f32(fs[o_acc + ACC_ALTITUDE] / n)
    fo[ip[O["episode_p_los"]] + w] = f32(fs[o_acc + ACC_P_LOS] / n)
    is_[ip[O["episode_length"]] + w] = length


@ti.kernel
def take_actions(act: ti.types.ndarray(), f: ti.types.ndarray(), i: ti.types.ndarray(), flag: ti.types.ndarray()):
    """Copy a large action batch into f's `act` region in parallel (a torch copy of this size
    would leave OpenMP threads spinning against the simulator's); flag[0] = non-finite values."""
    flag[0] = 0
    A = i[I_A]
    for w, n in ti.ndrange(act.shape[0], act.shape[1]):
        o = i[O["act"]] + (w * act.shape[1] + n) * A
        for k in range(A):
            v = act[w, n, k]
            f[o + k] = v
            if not (ti.abs(v) <= 3.0e38):  # false for NaN and +-inf
                ti.atomic_add(flag[0], 1)


@ti.kernel
def reset_kernel(f: ti.types.ndarray(), i: ti.types.ndarray(), b: ti.types.ndarray(), serial: ti.template()):
    """Reset every world (episode counters already set by the caller). f, i, b: the env's
    float, int (parameter block first) and flag buffers (layout.py)."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for w in range(i[IP["W"]]):
        reset_world(w, f, i, b, i, i)
        write_obs_state(w, 1, f, i, f, b, i, i)


@ti.kernel
def step_kernel(f: ti.types.ndarray(), i: ti.types.ndarray(), b: ti.types.ndarray(), serial: ti.template()):
    """One step of every world (actions in f's `act` region), with same-step autoreset of finished ones."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for w in range(i[IP["W"]]):
        step_world(w, f, i, f, b, i, i, ALL_PHASES)


@ti.kernel
def step_phases_kernel(f: ti.types.ndarray(), i: ti.types.ndarray(), b: ti.types.ndarray(), serial: ti.template(),
                       phases: ti.template()):
    """step_kernel with only the `phases` (a PH_* mask) compiled in: for profiling alone."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for w in range(i[IP["W"]]):
        step_world(w, f, i, f, b, i, i, phases)
