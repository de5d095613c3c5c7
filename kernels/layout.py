"""Where every quantity lives in the env's flat buffers, and the parameter block.

Three flat buffers hold everything, since each kernel argument costs launch time (about
12 µs per torch tensor here, most of a one-world step): `f` float32 (this step's actions,
state and outputs), `i` int32 (the int parameter block `ip` at offset 0, the float64
parameters as int32 pairs after it, read with `regions.fpv`, then state, scratch and
outputs) and `b` uint8 flags. A region `name` of
per-world shape `shape` occupies a contiguous block of `W * prod(shape)` elements, so
`buffer[off:off + W*size].view(W, *shape)` is a contiguous zero-copy view. The kernels'
functions name the float buffer `fs` where they read state and `fo` where they write
outputs, and the int buffer `is_` / `ip`: the same arrays under the names of their roles.
Offsets and sizes sit in `ip` at the `IP` slots, float parameters at the `FP` slots (`fpv`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tirelay.config import A2G_FIELDS, ALTITUDE_MODES, CHANNELS, INTERFERENCES, NFZ_MODES, RelayConfig
from tirelay.spec import FSPL_KM_GHZ_DB, N_ACC, N_TERMS, obs_segments, state_segments

# ---- int parameter slots -------------------------------------------------
_IP_NAMES = [
    "N", "M", "K", "C", "D", "DS", "OBS_NFZ", "MODE", "MAX_STEPS", "SPAWN_TRIES",
    "K_LO", "K_HI", "A", "CHANNEL", "ALT_MODE", "INTERFERENCE", "N_CHANNELS",
]
# float parameter slots (order = RelayConfig field names)
FP_FIELDS = [
    "area_m", "uav_altitude_m", "move_max", "power_min_dbm", "power_max_dbm", "uav_speed_scale",
    "nfz_r_min", "nfz_r_max", "gp_max_speed", "gp_turn_prob", "freq_ghz", "sigma_ag_db",
    "sigma_aa_db", "g_ant_db", "rssi_th_dbm", "rssi_scale_db", "link_threshold", "battery_mah",
    "e_hover_mah", "k_move_mah_per_m", "k_comm_mah_per_w", "d_safe_ag_m", "d_max_ag_m",
    "hover_eps", "d_safe_uu_m", "d_max_uu_m", "w_dist", "w_comm", "w_explore", "w_energy",
    "w_nfz", "w_hover", "w_uav", "alt_min_m", "alt_max_m", "climb_max_m", "k_climb_mah_per_m",
    "noise_dbm", "sinr_th_db", "sinr_scale_db",
]
# derived: the FSPL constant, the air-to-ground channel's values (set or from the preset), the
# noise floor in mW
FP_DERIVED = ["fspl_const_db", *A2G_FIELDS, "noise_mw"]
FP = {name: i for i, name in enumerate(FP_FIELDS + FP_DERIVED)}


# (buffer, name, per-world shape as a function of dims)
_REGIONS = [
    # float32 state
    ("f", "act", lambda d: (d["N"], d["A"])),  # this step's actions, copied in by the env
    ("f", "uav_pos", lambda d: (d["N"], 2)),
    ("f", "uav_alt", lambda d: (d["N"],)),
    ("f", "battery_mah", lambda d: (d["N"],)),
    ("f", "power_dbm", lambda d: (d["N"],)),
    ("f", "gp_pos", lambda d: (d["M"], 2)),
    ("f", "gp_vel", lambda d: (d["M"], 2)),
    ("f", "gp_speed", lambda d: (d["M"],)),
    ("f", "nfz", lambda d: (d["K"], 3)),
    ("f", "acc", lambda d: (N_ACC,)),
    # int32 state, scratch and outputs
    ("i", "seed", lambda d: ()),
    ("i", "world_id", lambda d: ()),
    ("i", "nfz_count", lambda d: ()),
    ("i", "t", lambda d: ()),
    ("i", "episode", lambda d: ()),
    ("i", "explore", lambda d: (d["C"], d["C"])),
    ("i", "scratch_active", lambda d: (d["N"],)),
    ("i", "scratch_label", lambda d: (d["N"],)),
    ("i", "scratch_taken", lambda d: (d["K"],)),
    ("i", "scratch_gpmask", lambda d: (d["M"],)),
    # this step's RSSI of every link, float64 as int32 pairs (regions.store_f64): the SINRs read them
    ("i", "scratch_rssi_ug", lambda d: (d["N"], d["M"], 2)),
    ("i", "scratch_rssi_uu", lambda d: (d["N"], d["N"], 2)),
    ("i", "live_uavs", lambda d: ()),
    ("i", "nfz_violations", lambda d: ()),
    ("i", "episode_length", lambda d: ()),
    # float32 outputs
    ("f", "obs", lambda d: (d["N"], d["D"])),
    ("f", "state", lambda d: (d["DS"],)),
    ("f", "reward", lambda d: ()),
    ("f", "r_dist", lambda d: ()),
    ("f", "r_comm", lambda d: ()),
    ("f", "r_explore", lambda d: ()),
    ("f", "p_energy", lambda d: ()),
    ("f", "p_nfz", lambda d: ()),
    ("f", "p_hover", lambda d: ()),
    ("f", "r_uav", lambda d: ()),
    ("f", "coverage", lambda d: ()),
    ("f", "connectivity", lambda d: ()),
    ("f", "energy_mah", lambda d: ()),
    ("f", "p_los", lambda d: ()),
    ("f", "altitude_m", lambda d: ()),
    ("f", "sinr_db", lambda d: ()),
    ("f", "interference_limited", lambda d: ()),
    ("f", "power_out", lambda d: (d["N"],)),
    ("f", "p_ug", lambda d: (d["N"], d["M"])),
    ("f", "p_uu", lambda d: (d["N"], d["N"])),
    ("f", "final_obs", lambda d: (d["N"], d["D"])),
    ("f", "final_state", lambda d: (d["DS"],)),
    ("f", "episode_return", lambda d: ()),
    ("f", "episode_terms", lambda d: (N_TERMS,)),
    ("f", "episode_coverage", lambda d: ()),
    ("f", "episode_connectivity", lambda d: ()),
    ("f", "episode_energy_mah", lambda d: ()),
    ("f", "episode_nfz_violations", lambda d: ()),
    ("f", "episode_altitude_m", lambda d: ()),
    ("f", "episode_p_los", lambda d: ()),
    # uint8 flags
    ("b", "alive", lambda d: (d["N"],)),
    ("b", "alive_out", lambda d: (d["N"],)),
    ("b", "terminated", lambda d: (d["N"],)),
    ("b", "truncated", lambda d: ()),
    ("b", "done", lambda d: ()),
    ("b", "link_ug", lambda d: (d["N"], d["M"])),
    ("b", "link_uu", lambda d: (d["N"], d["N"])),
    ("b", "los_ug", lambda d: (d["N"], d["M"])),
    ("b", "covered", lambda d: (d["M"],)),
    ("b", "limited_ug", lambda d: (d["N"], d["M"])),
    ("b", "limited_uu", lambda d: (d["N"], d["N"])),
]
REGION_NAMES = [r[1] for r in _REGIONS]
# Where each observation / state segment starts (tirelay.spec): the kernels write through these.
OBS_SEGMENT_NAMES = list(obs_segments(RelayConfig()))
STATE_SEGMENT_NAMES = list(state_segments(RelayConfig()))
IP_NAMES = (_IP_NAMES + ["W"] + [f"OFF_{n.upper()}" for n in REGION_NAMES]
            + [f"OBS_AT_{n.upper()}" for n in OBS_SEGMENT_NAMES] + [f"STATE_AT_{n.upper()}" for n in STATE_SEGMENT_NAMES])
IP = {name: i for i, name in enumerate(IP_NAMES)}
IP_SLOTS = len(IP_NAMES)

# Elements between regions. Without it, with W a power of two every region of a world
# starts at the same cache set, and W=4096 ran 3x slower than W=2048 (set conflicts).
_PAD = 80

# Flat index limit: Taichi ndarray indices are int32 here.
_MAX_INDEX = 2**31 - 1


# The layout's versions: what each one added, so that an env state saved under an earlier one
# (a checkpoint's `RelayEnv.state_dict`) still loads, region by region (`RelayEnv.load_state_dict`).
LAYOUT_VERSION = 3
ADDED_IN_VERSION = {
    2: {  # docs/model.md §14, co-channel interference (2026-12-22)
        "ip": {"INTERFERENCE", "N_CHANNELS"},
        "fp": {"noise_dbm", "sinr_th_db", "sinr_scale_db", "noise_mw"},
        "regions": {"scratch_rssi_ug", "scratch_rssi_uu", "sinr_db", "interference_limited"},
        "segments": {"own_channel", "uav_power", "uav_same_channel", "uav_channel"},
    },
    3: {"regions": {"limited_ug", "limited_uu"}},  # §14's per-link flags, for the renderer (2026-12-22)
}


def _missing_in(version: int) -> dict[str, set[str]]:
    """The names a layout of `version` lacks against the current one."""
    out: dict[str, set[str]] = {"ip": set(), "fp": set(), "regions": set(), "segments": set()}
    for v, added in ADDED_IN_VERSION.items():
        if v > version:
            for kind, names in added.items():
                out[kind] |= names
    return out


@dataclass
class Layout:
    """Offsets of every region for one config and batch size `num_worlds` (under layout `version`:
    only the current one runs; earlier ones place the regions of saved states)."""

    config: RelayConfig
    num_worlds: int
    version: int = LAYOUT_VERSION
    sizes: dict[str, int] = field(default_factory=dict)  # buffer -> total elements
    regions: dict[str, tuple[str, int, tuple[int, ...]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c, W = self.config, self.num_worlds
        self.dims = {"N": c.n_uavs, "A": c.act_dim, "M": c.n_ground, "K": c.k_max, "C": c.explore_cells,
                     "D": c.obs_dim, "DS": c.state_dim}
        missing = _missing_in(self.version)
        ip_slots = len([n for n in IP_NAMES if n not in missing["ip"]
                        and n.split("_AT_", 1)[-1].lower() not in missing["segments"]
                        and (not n.startswith("OFF_") or n[4:].lower() not in missing["regions"])])
        fp_slots = len([n for n in FP if n not in missing["fp"]])
        # the int parameter block opens buffer i, then the float64 parameters as int32 pairs
        self.sizes = {"f": 0, "i": ip_slots + 2 * fp_slots + _PAD, "b": 0}
        for buf, name, shape_fn in _REGIONS:
            if name in missing["regions"]:
                continue
            shape = tuple(shape_fn(self.dims))
            self.regions[name] = (buf, self.sizes[buf], shape)
            self.sizes[buf] += (W * math.prod(shape) if shape else W) + _PAD
        for buf, n in self.sizes.items():
            if n > _MAX_INDEX:
                raise ValueError(f"{W} worlds of this config need {n} elements in buffer {buf!r}, "
                                 f"above the int32 index limit; use fewer worlds")

    def int_params(self) -> np.ndarray:
        c = self.config
        lo, hi = c.nfz_range
        vals = {**self.dims, "OBS_NFZ": c.obs_nfz, "MODE": NFZ_MODES.index(c.nfz_mode),
                "MAX_STEPS": c.max_steps, "SPAWN_TRIES": c.spawn_tries,
                "K_LO": lo, "K_HI": hi, "CHANNEL": CHANNELS.index(c.channel),
                "ALT_MODE": ALTITUDE_MODES.index(c.altitude_mode),
                "INTERFERENCE": INTERFERENCES.index(c.interference), "N_CHANNELS": c.n_channels,
                "W": self.num_worlds}
        for name in REGION_NAMES:
            vals[f"OFF_{name.upper()}"] = self.regions[name][1]
        for name, seg in obs_segments(c).items():
            vals[f"OBS_AT_{name.upper()}"] = seg.start
        for name, seg in state_segments(c).items():
            vals[f"STATE_AT_{name.upper()}"] = seg.start
        return np.array([vals[n] for n in IP_NAMES], dtype=np.int32)

    def float_params(self) -> np.ndarray:
        c = self.config
        a2g = c.a2g
        derived = ([20.0 * math.log10(c.freq_ghz) + FSPL_KM_GHZ_DB] + [a2g[n] for n in A2G_FIELDS]
                   + [10.0 ** (c.noise_dbm / 10.0)])
        return np.array([float(getattr(c, n)) for n in FP_FIELDS] + derived, dtype=np.float64)
