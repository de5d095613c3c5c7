"""Counter-based RNG as Taichi functions: bit-identical twin of `tirelay/rng.py`."""

from tirelay.kernels.runtime import ti

from tirelay.rng import AS241_A, AS241_B, AS241_C, AS241_D, AS241_E, AS241_F, GOLDEN, M1, M2

INV_2_24 = 1.0 / 16777216.0
TWO_PI = 6.283185307179586


@ti.func
def mix32(x):
    x ^= x >> ti.u32(16)
    x *= ti.u32(M1)
    x ^= x >> ti.u32(15)
    x *= ti.u32(M2)
    x ^= x >> ti.u32(16)
    return x


@ti.func
def world_key(seed, world, episode, step):
    h = mix32(ti.cast(seed, ti.u32) ^ ti.u32(GOLDEN))
    h = mix32(h ^ ti.cast(world, ti.u32))
    h = mix32(h ^ ti.cast(episode, ti.u32))
    return mix32(h ^ ti.cast(step, ti.u32))


@ti.func
def draw_bits(key, stream, item):
    h = mix32(key ^ ti.u32(stream))
    return mix32(h ^ ti.cast(item, ti.u32))


@ti.func
def uniform(bits) -> ti.f64:
    return ti.cast(bits >> ti.u32(8), ti.f64) * INV_2_24



@ti.func
def uniform_open(bits) -> ti.f64:
    return (ti.cast(bits >> ti.u32(8), ti.f64) + 0.5) * INV_2_24


@ti.func
def _poly(coef: ti.template(), r) -> ti.f64:
    v = coef[7] + 0.0 * r
    for k in ti.static(range(6, -1, -1)):
        v = v * r + coef[k]
    return v


@ti.func
def normal_icdf(p) -> ti.f64:
    """Inverse standard normal CDF for p in (0, 1) (AS241), twin of tirelay.rng.normal_icdf."""
    q = p - 0.5
    z = 0.0
    if ti.abs(q) <= 0.425:
        r = 0.180625 - q * q
        z = q * _poly(AS241_A, r) / _poly(AS241_B, r)
    else:
        t = ti.sqrt(-ti.log(p if q < 0.0 else 1.0 - p))
        if t <= 5.0:
            z = _poly(AS241_C, t - 1.6) / _poly(AS241_D, t - 1.6)
        else:
            z = _poly(AS241_E, t - 5.0) / _poly(AS241_F, t - 5.0)
        if q < 0.0:
            z = -z
    return z


@ti.func
def normal(bits) -> ti.f64:
    return normal_icdf(uniform_open(bits))


@ti.func
def exp1(bits) -> ti.f64:
    return -ti.log(uniform_open(bits))
