"""Counter-based random numbers, NumPy twin of `kernels/rng.py` (same bits for the same key).

Every draw is a pure function of (seed, world, episode, step, stream, item) — MODEL.md §10 —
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
S_SHADOW_AG_A = 13
S_SHADOW_AG_B = 14
S_FADE_AG = 15
S_SHADOW_AA_A = 16
S_SHADOW_AA_B = 17
S_FADE_AA = 18


def world_seeds(seed, num_worlds: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-world (seed, world id) for `seed` = an int, or a sequence of S replica seeds.

    With S seeds the batch is split into S equal consecutive blocks; block s is seeded
    with seed[s] and numbers its worlds 0..W/S-1, so it reproduces a batch of W/S worlds
    made with that one seed (a population of independent replicas in one env).
    """
    seeds = [int(seed)] if isinstance(seed, (int, np.integer)) else [int(s) for s in seed]
    if not seeds or num_worlds % len(seeds):
        raise ValueError(f"{num_worlds} worlds cannot be split evenly among {len(seeds)} replica seeds")
    per = num_worlds // len(seeds)
    s = np.repeat(np.array([x & 0xFFFFFFFF for x in seeds], dtype=np.uint32), per)
    ids = np.tile(np.arange(per, dtype=np.int32), len(seeds))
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


def uniform_pos(bits: np.ndarray) -> np.ndarray:
    """(0, 1] float64, kept away from 0 so logarithms stay finite (MODEL §12.10)."""
    return ((bits >> np.uint32(8)).astype(np.float64) + 1.0) * INV_2_24


def normal(bits_a: np.ndarray, bits_b: np.ndarray) -> np.ndarray:
    """Standard normal by Box–Muller from two independent draws."""
    return np.sqrt(-2.0 * np.log(uniform_pos(bits_a))) * np.cos(TWO_PI * uniform(bits_b))


def uniform_open(bits: np.ndarray) -> np.ndarray:
    """(0, 1) float64: both ends excluded."""
    return ((bits >> np.uint32(8)).astype(np.float64) + 0.5) * INV_2_24


def exp1(bits: np.ndarray) -> np.ndarray:
    """Exp(1) draw: the Rayleigh power gain g with E[g] = 1, never 0 (finite losses)."""
    return -np.log(uniform_open(bits))
