"""Where every quantity lives in the env's flat buffers, and the parameter block.

Four flat buffers hold everything (few kernel arguments, since each costs a launch
overhead): `fs` float32 state, `is_` int32 state and outputs, `fo` float32 outputs,
`bo` uint8 flags. A region `name` of per-world shape `shape` occupies a contiguous
block of `W * prod(shape)` elements, so `buffer[off:off + W*size].view(W, *shape)` is a
contiguous zero-copy view. Offsets and sizes reach the kernels in the int32 block `ip`,
float parameters in the float64 block `fp`; their slots are the `IP_*`/`FP_*` constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tirelay.config import A2G_FIELDS, ALTITUDE_MODES, CHANNELS, NFZ_MODES, RelayConfig
from tirelay.spec import FSPL_KM_GHZ_DB, N_ACC, N_TERMS, obs_segments, state_segments

# ---- int parameter slots -------------------------------------------------
_IP_NAMES = [
    "N", "M", "K", "C", "D", "DS", "OBS_NFZ", "MODE", "MAX_STEPS", "SPAWN_TRIES",
    "K_LO", "K_HI", "A", "CHANNEL", "ALT_MODE",
]
# float parameter slots (order = RelayConfig field names)
FP_FIELDS = [
    "area_m", "uav_altitude_m", "move_max", "power_min_dbm", "power_max_dbm", "uav_speed_scale",
    "nfz_r_min", "nfz_r_max", "gp_max_speed", "gp_turn_prob", "freq_ghz", "sigma_ag_db",
    "sigma_aa_db", "g_ant_db", "rssi_th_dbm", "rssi_scale_db", "link_threshold", "battery_mah",
    "e_hover_mah", "k_move_mah_per_m", "k_comm_mah_per_w", "d_safe_ag_m", "d_max_ag_m",
    "hover_eps", "d_safe_uu_m", "d_max_uu_m", "w_dist", "w_comm", "w_explore", "w_energy",
    "w_nfz", "w_hover", "w_uav", "alt_min_m", "alt_max_m", "climb_max_m", "k_climb_mah_per_m",
]
# derived: the FSPL constant, then the air-to-ground channel's values (set or from the preset)
FP_DERIVED = ["fspl_const_db", *A2G_FIELDS]
FP = {name: i for i, name in enumerate(FP_FIELDS + FP_DERIVED)}


# (buffer, name, per-world shape as a function of dims)
_REGIONS = [
    # float32 state
    ("fs", "uav_pos", lambda d: (d["N"], 2)),
    ("fs", "uav_alt", lambda d: (d["N"],)),
    ("fs", "battery_mah", lambda d: (d["N"],)),
    ("fs", "power_dbm", lambda d: (d["N"],)),
    ("fs", "gp_pos", lambda d: (d["M"], 2)),
    ("fs", "gp_vel", lambda d: (d["M"], 2)),
    ("fs", "gp_speed", lambda d: (d["M"],)),
    ("fs", "nfz", lambda d: (d["K"], 3)),
    ("fs", "acc", lambda d: (N_ACC,)),
    # int32 state, scratch and outputs
    ("is_", "seed", lambda d: ()),
    ("is_", "world_id", lambda d: ()),
    ("is_", "nfz_count", lambda d: ()),
    ("is_", "t", lambda d: ()),
    ("is_", "episode", lambda d: ()),
    ("is_", "explore", lambda d: (d["C"], d["C"])),
    ("is_", "scratch_active", lambda d: (d["N"],)),
    ("is_", "scratch_label", lambda d: (d["N"],)),
    ("is_", "scratch_taken", lambda d: (d["K"],)),
    ("is_", "scratch_gpmask", lambda d: (d["M"],)),
    ("is_", "live_uavs", lambda d: ()),
    ("is_", "nfz_violations", lambda d: ()),
    ("is_", "episode_length", lambda d: ()),
    # float32 outputs
    ("fo", "obs", lambda d: (d["N"], d["D"])),
    ("fo", "state", lambda d: (d["DS"],)),
    ("fo", "reward", lambda d: ()),
    ("fo", "r_dist", lambda d: ()),
    ("fo", "r_comm", lambda d: ()),
    ("fo", "r_explore", lambda d: ()),
    ("fo", "p_energy", lambda d: ()),
    ("fo", "p_nfz", lambda d: ()),
    ("fo", "p_hover", lambda d: ()),
    ("fo", "r_uav", lambda d: ()),
    ("fo", "coverage", lambda d: ()),
    ("fo", "connectivity", lambda d: ()),
    ("fo", "energy_mah", lambda d: ()),
    ("fo", "p_los", lambda d: ()),
    ("fo", "altitude_m", lambda d: ()),
    ("fo", "power_out", lambda d: (d["N"],)),
    ("fo", "p_ug", lambda d: (d["N"], d["M"])),
    ("fo", "p_uu", lambda d: (d["N"], d["N"])),
    ("fo", "final_obs", lambda d: (d["N"], d["D"])),
    ("fo", "final_state", lambda d: (d["DS"],)),
    ("fo", "episode_return", lambda d: ()),
    ("fo", "episode_terms", lambda d: (N_TERMS,)),
    ("fo", "episode_coverage", lambda d: ()),
    ("fo", "episode_connectivity", lambda d: ()),
    ("fo", "episode_energy_mah", lambda d: ()),
    ("fo", "episode_nfz_violations", lambda d: ()),
    ("fo", "episode_altitude_m", lambda d: ()),
    ("fo", "episode_p_los", lambda d: ()),
    # uint8 flags
    ("bo", "alive", lambda d: (d["N"],)),
    ("bo", "alive_out", lambda d: (d["N"],)),
    ("bo", "terminated", lambda d: (d["N"],)),
    ("bo", "truncated", lambda d: ()),
    ("bo", "done", lambda d: ()),
    ("bo", "link_ug", lambda d: (d["N"], d["M"])),
    ("bo", "link_uu", lambda d: (d["N"], d["N"])),
    ("bo", "los_ug", lambda d: (d["N"], d["M"])),
    ("bo", "covered", lambda d: (d["M"],)),
]
REGION_NAMES = [r[1] for r in _REGIONS]
# Where each observation / state segment starts (tirelay.spec): the kernels write through these.
OBS_SEGMENT_NAMES = list(obs_segments(RelayConfig()))
STATE_SEGMENT_NAMES = list(state_segments(RelayConfig()))
IP_NAMES = (_IP_NAMES + ["W"] + [f"OFF_{n.upper()}" for n in REGION_NAMES]
            + [f"OBS_AT_{n.upper()}" for n in OBS_SEGMENT_NAMES] + [f"STATE_AT_{n.upper()}" for n in STATE_SEGMENT_NAMES])
IP = {name: i for i, name in enumerate(IP_NAMES)}

# Elements between regions. Without it, with W a power of two every region of a world
# starts at the same cache set, and W=4096 ran 3x slower than W=2048 (set conflicts).
_PAD = 80

# Flat index limit: Taichi ndarray indices are int32 here.
_MAX_INDEX = 2**31 - 1


@dataclass
class Layout:
    """Offsets of every region for one config and batch size `num_worlds`."""

    config: RelayConfig
    num_worlds: int
    sizes: dict[str, int] = field(default_factory=dict)  # buffer -> total elements
    regions: dict[str, tuple[str, int, tuple[int, ...]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c, W = self.config, self.num_worlds
        self.dims = {"N": c.n_uavs, "M": c.n_ground, "K": c.k_max, "C": c.explore_cells,
                     "D": c.obs_dim, "DS": c.state_dim}
        self.sizes = {"fs": 0, "is_": 0, "fo": 0, "bo": 0}
        for buf, name, shape_fn in _REGIONS:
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
                "K_LO": lo, "K_HI": hi, "A": c.act_dim, "CHANNEL": CHANNELS.index(c.channel),
                "ALT_MODE": ALTITUDE_MODES.index(c.altitude_mode), "W": self.num_worlds}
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
        derived = [20.0 * math.log10(c.freq_ghz) + FSPL_KM_GHZ_DB] + [a2g[n] for n in A2G_FIELDS]
        return np.array([float(getattr(c, n)) for n in FP_FIELDS] + derived, dtype=np.float64)
