"""Slots of the int parameter block as compile-time constants, and small casts.

`O[name]` is the slot in `ip` holding the offset of region `name` (see layout.py);
`OBS_AT[segment]` / `STATE_AT[segment]` hold where a segment of tirelay.spec starts.
"""

from tirelay.kernels.layout import IP, IP_SLOTS
from tirelay.kernels.runtime import ti

MODE_BLOCK = 1
MODE_DESTROY = 2
INF = 1e300

# int slots, as compile-time constants
I_N, I_M, I_K, I_C, I_D, I_DS = IP["N"], IP["M"], IP["K"], IP["C"], IP["D"], IP["DS"]
I_OBS_NFZ, I_MODE, I_MAX_STEPS, I_TRIES = IP["OBS_NFZ"], IP["MODE"], IP["MAX_STEPS"], IP["SPAWN_TRIES"]
I_K_LO, I_K_HI = IP["K_LO"], IP["K_HI"]
I_A, I_CHANNEL, I_ALT_MODE = IP["A"], IP["CHANNEL"], IP["ALT_MODE"]
I_INTERFERENCE, I_N_CHANNELS = IP["INTERFERENCE"], IP["N_CHANNELS"]
CHANNEL_A2G = 1  # CHANNELS.index("a2g")
ALT_ACTION = 1  # ALTITUDE_MODES.index("action")
COCHANNEL = 1  # INTERFERENCES.index("cochannel")
O = {name[4:].lower(): idx for name, idx in IP.items() if name.startswith("OFF_")}
# slots holding where each observation (OBS_AT) and state (STATE_AT) segment starts (tirelay.spec)
OBS_AT = {name[7:].lower(): idx for name, idx in IP.items() if name.startswith("OBS_AT_")}
STATE_AT = {name[9:].lower(): idx for name, idx in IP.items() if name.startswith("STATE_AT_")}


@ti.func
def f32(x):
    return ti.cast(x, ti.f32)


@ti.func
def u8(x):
    return ti.cast(x, ti.u8)


@ti.func
def load_f64(i: ti.template(), o) -> ti.f64:
    """The float64 stored as two int32 words (low first) at i[o], i[o + 1]."""
    lo = ti.cast(ti.cast(i[o], ti.u32), ti.u64)
    hi = ti.cast(ti.cast(i[o + 1], ti.u32), ti.u64)
    return ti.bit_cast((hi << ti.u64(32)) | lo, ti.f64)


@ti.func
def store_f64(i: ti.template(), o, x):
    """Store float64 x as two int32 words at i[o], i[o + 1] (read back exactly by load_f64)."""
    bits = ti.bit_cast(ti.cast(x, ti.f64), ti.u64)
    i[o] = ti.bit_cast(ti.cast(bits & ti.u64(0xFFFFFFFF), ti.u32), ti.i32)
    i[o + 1] = ti.bit_cast(ti.cast(bits >> ti.u64(32), ti.u32), ti.i32)


@ti.func
def fpv(i: ti.template(), slot) -> ti.f64:
    """Float parameter `slot` (FP): a float64 stored as two int32 words right after the int
    parameter block, so the parameters travel in the int buffer (one kernel argument fewer)."""
    return load_f64(i, IP_SLOTS + 2 * slot)
