"""Counter-based random numbers, NumPy twin of `kernels/rng.py` (same bits for the same key).

Every draw is a pure function of (seed, world, episode, step, stream, item) — docs/model.md §10 —
so a world's trajectory does not depend on the batch size, thread count or backend.

    key  = world_key(seed, world, episode, step)        # uint32, once per world-step
    bits = draw_bits(key, stream, item)                 # uint32, once per draw

`mix32` is Chris Wellons' "lowbias32" integer hash (a bijection on 32-bit words).
Conversions to floats are done in float64 (see docs/model-notes.md, "Precision").
"""

from __future__ import annotations

import numpy as np

M1 = 0x7FEB352D
M2 = 0x846CA68B
GOLDEN = 0x9E3779B9
TWO_PI = 6.283185307179586
INV_2_24 = 1.0 / 16777216.0

# Streams: reset draws use step = 0; the step from t to t+1 uses step = t + 1.
S_NFZ_COUNT = 1
S_NFZ_X = 2
S_NFZ_Y = 3
S_NFZ_R = 4
S_UAV_X = 5
S_UAV_Y = 6
S_GP_X = 7
S_GP_Y = 8
S_GP_SPEED = 9
S_GP_HEADING = 10
S_GP_TURN = 11
S_GP_TURN_HEADING = 12
S_SHADOW_AG = 13
S_FADE_AG = 15
S_SHADOW_AA = 16
S_FADE_AA = 18
S_LOS_AG = 19  # channel="a2g": the LoS/NLoS draw of air-ground link i -> j, item i * M + j (docs/model.md §13)

# Wichura's AS241 (PPND16) inverse normal CDF, relative error ~1e-16: a rational function
# in the centre (85% of draws, no transcendental) and sqrt(-log) in the tails. Cheaper
# than Box-Muller's log + sqrt + cos and needs one draw. Lowest degree first.
AS241_A = (3.3871328727963666080e0, 1.3314166789178437745e+2, 1.9715909503065514427e+3,
           1.3731693765509461125e+4, 4.5921953931549871457e+4, 6.7265770927008700853e+4,
           3.3430575583588128105e+4, 2.5090809287301226727e+3)
AS241_B = (1.0, 4.2313330701600911252e+1, 6.8718700749205790830e+2, 5.3941960214247511077e+3,
           2.1213794301586595867e+4, 3.9307895800092710610e+4, 2.8729085735721942674e+4,
           5.2264952788528545610e+3)
AS241_C = (1.42343711074968357734e0, 4.63033784615654529590e0, 5.76949722146069140550e0,
           3.64784832476320460504e0, 1.27045825245236838258e0, 2.41780725177450611770e-1,
           2.27238449892691845833e-2, 7.74545014278341407640e-4)
AS241_D = (1.0, 2.05319162663775882187e0, 1.67638483018380384940e0, 6.89767334985100004550e-1,
           1.48103976427480074590e-1, 1.51986665636164571966e-2, 5.47593808499534494600e-4,
           1.05075007164441684324e-9)
AS241_E = (6.65790464350110377720e0, 5.46378491116411436990e0, 1.78482653991729133580e0,
           2.96560571828504891230e-1, 2.65321895265761230930e-2, 1.24266094738807843860e-3,
           2.71155556874348757815e-5, 2.01033439929228813265e-7)
AS241_F = (1.0, 5.99832206555887937690e-1, 1.36929880922735805310e-1, 1.48753612908506148525e-2,
           7.86869131145613259100e-4, 1.84631831751005468180e-5, 1.42151175831644588870e-7,
           2.04426310338993978564e-15)


def world_seeds(seed, num_worlds: int, first_world: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Per-world (seed, world id) for `seed` = an int, or a sequence of S replica seeds.

    With S seeds the batch is split into S equal consecutive blocks; block s is seeded
    with seed[s] and numbers its worlds 0..W/S-1, so it reproduces a batch of W/S worlds
    made with that one seed (a population of independent replicas in one env).
    `first_world` shifts the numbers to first_world..first_world+W/S-1: worlds
    first_world.. of each replica of a larger batch (a slice of it stepped elsewhere).
    """
    seeds = [int(seed)] if isinstance(seed, (int, np.integer)) else [int(s) for s in seed]
    if not seeds or num_worlds % len(seeds):
        raise ValueError(f"{num_worlds} worlds cannot be split evenly among {len(seeds)} replica seeds")
    per = num_worlds // len(seeds)
    s = np.repeat(np.array([x & 0xFFFFFFFF for x in seeds], dtype=np.uint32), per)
    if first_world < 0:
        raise ValueError(f"first_world must be >= 0, got {first_world}")
    ids = np.tile(np.arange(first_world, first_world + per, dtype=np.int32), len(seeds))
    return s, ids


def mix32(x) -> np.ndarray:
    """lowbias32 on uint32 arrays (wrapping arithmetic)."""
    x = np.array(x, dtype=np.uint32, ndmin=1)
    x ^= x >> np.uint32(16)
    x *= np.uint32(M1)
    x ^= x >> np.uint32(15)
    x *= np.uint32(M2)
    x ^= x >> np.uint32(16)
    return x


def world_key(seed: int, world: int, episode: int, step: int) -> np.ndarray:
    """The per-world-step key, shape (1,) uint32."""
    h = mix32(np.uint32(seed & 0xFFFFFFFF) ^ np.uint32(GOLDEN))
    h = mix32(h ^ np.uint32(world))
    h = mix32(h ^ np.uint32(episode))
    return mix32(h ^ np.uint32(step))


def draw_bits(key: np.ndarray, stream: int, item) -> np.ndarray:
    """32 random bits for each item (an int or an array of ints)."""
    h = mix32(key ^ np.uint32(stream))
    return mix32(h ^ np.asarray(item, dtype=np.uint32))


def uniform(bits: np.ndarray) -> np.ndarray:
    """[0, 1) float64 with 24 random bits (exactly representable in float32)."""
    return (bits >> np.uint32(8)).astype(np.float64) * INV_2_24



def _poly(coef, r):
    v = coef[7]
    for c in coef[6::-1]:
        v = v * r + c
    return v


def normal_icdf(p: np.ndarray) -> np.ndarray:
    """Inverse standard normal CDF for p in (0, 1) (AS241)."""
    q = p - 0.5
    r = 0.180625 - q * q
    centre = q * _poly(AS241_A, r) / _poly(AS241_B, r)
    t = np.sqrt(-np.log(np.where(q < 0.0, p, 1.0 - p)))
    tail = np.where(t <= 5.0, _poly(AS241_C, t - 1.6) / _poly(AS241_D, t - 1.6),
                    _poly(AS241_E, t - 5.0) / _poly(AS241_F, t - 5.0))
    return np.where(np.abs(q) <= 0.425, centre, np.where(q < 0.0, -tail, tail))


def normal(bits: np.ndarray) -> np.ndarray:
    """Standard normal from one draw (inverse CDF of a uniform in (0, 1))."""
    return normal_icdf(uniform_open(bits))


def uniform_open(bits: np.ndarray) -> np.ndarray:
    """(0, 1) float64: both ends excluded."""
    return ((bits >> np.uint32(8)).astype(np.float64) + 0.5) * INV_2_24


def exp1(bits: np.ndarray) -> np.ndarray:
    """Exp(1) draw: the Rayleigh power gain g with E[g] = 1, never 0 (finite losses)."""
    return -np.log(uniform_open(bits))
