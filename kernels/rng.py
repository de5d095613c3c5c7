"""Counter-based RNG as Taichi functions: bit-identical twin of `tirelay/rng.py`."""

from tirelay.kernels.runtime import ti

from tirelay.rng import GOLDEN, M1, M2  # one source of truth for the constants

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
def uniform_pos(bits) -> ti.f64:
    return (ti.cast(bits >> ti.u32(8), ti.f64) + 1.0) * INV_2_24


@ti.func
def uniform_open(bits) -> ti.f64:
    return (ti.cast(bits >> ti.u32(8), ti.f64) + 0.5) * INV_2_24


@ti.func
def normal(bits_a, bits_b) -> ti.f64:
    return ti.sqrt(-2.0 * ti.log(uniform_pos(bits_a))) * ti.cos(TWO_PI * uniform(bits_b))


@ti.func
def exp1(bits) -> ti.f64:
    return -ti.log(uniform_open(bits))
