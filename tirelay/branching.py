"""Branching worlds: copying the full state of some worlds into other world slots.

`RelayEnv.copy_worlds` and `ReferenceEnv.copy_worlds` share the checks here. A world's
random identity is its (seed, world id) pair: every draw is a function of it, the episode
counter and the step counter (`tirelay.rng`). A copy with `same_randomness=True` takes the
source's identity too, so the clone replays its source's future exactly under the same
actions; without it the destination keeps its own identity and draws a future of its own.
"""

from __future__ import annotations

import numpy as np
import torch


def world_indices(name: str, idx, num_worlds: int) -> np.ndarray:
    """`idx` (an int, a sequence of ints or an integer tensor / array) as a 1-D int64 array of
    world indices in [0, num_worlds); one clear error otherwise."""
    if isinstance(idx, torch.Tensor):
        if idx.dtype.is_floating_point or idx.dtype == torch.bool or idx.is_complex():
            raise TypeError(f"{name} must hold integer world indices, got a {idx.dtype} tensor")
        arr = idx.detach().cpu().numpy().reshape(-1)
    else:
        arr = np.asarray(idx)
        if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer) or arr.size == 0):
            raise TypeError(f"{name} must hold integer world indices, got {idx!r}")
        arr = arr.reshape(-1)
    arr = arr.astype(np.int64)
    bad = (arr < 0) | (arr >= num_worlds)
    if bad.any():
        raise IndexError(f"{name}[{int(np.argmax(bad))}] = {int(arr[bad][0])} is not a world of an env of "
                         f"{num_worlds} worlds (indices 0 .. {num_worlds - 1})")
    return arr


def check_copy(src, dst, src_worlds: int, dst_worlds: int) -> tuple[np.ndarray, np.ndarray]:
    """(src, dst) as index arrays of equal length, every destination once."""
    s, d = world_indices("src", src, src_worlds), world_indices("dst", dst, dst_worlds)
    if len(s) != len(d):
        raise ValueError(f"src and dst must have the same length (one source per destination), got {len(s)} and {len(d)}")
    uniq, counts = np.unique(d, return_counts=True)
    if (counts > 1).any():
        raise ValueError(f"dst names world {int(uniq[counts > 1][0])} more than once; each destination takes one source")
    return s, d


def check_source_env(env, from_env) -> None:
    """`from_env` must be the same kind of env with the same config (so the same per-world layout)."""
    if type(from_env) is not type(env):
        raise TypeError(f"from_env must be a {type(env).__name__} like this env, got {type(from_env).__name__}")
    if from_env.config != env.config:
        mine, theirs = env.config.to_dict(), from_env.config.to_dict()
        differ = [k for k in mine if mine[k] != theirs.get(k)]
        raise ValueError("from_env has another config; worlds can only be copied between envs of the same config "
                         f"(fields that differ: {', '.join(differ)})")
    if getattr(from_env, "device", None) != getattr(env, "device", None):
        raise ValueError(f"from_env is on {from_env.device}, this env on {env.device}")
