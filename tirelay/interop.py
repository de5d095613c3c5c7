"""What the Gymnasium and PettingZoo interfaces share: spaces, action checks, info -> metrics.

The interfaces wrap a CPU `RelayEnv` and read its buffers through zero-copy NumPy views
(`numpy_views`); everything they hand to a user is a copy or a Python scalar.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from tirelay.config import RelayConfig
from tirelay.types import TERM_NAMES, StepResult

# Per-world metrics of one step (INFO_DOC), as they appear in the interfaces' infos.
STEP_FLOAT_KEYS = (*TERM_NAMES, "coverage", "connectivity", "energy_mah")
STEP_INT_KEYS = ("live_uavs", "nfz_violations")


def uav_observation_space(config: RelayConfig) -> spaces.Box:
    """One UAV's observation: Box(-1, 1, (obs_dim,), float32)."""
    return spaces.Box(-1.0, 1.0, (config.obs_dim,), np.float32)


def uav_action_space(config: RelayConfig) -> spaces.Box:
    """One UAV's action (a_x, a_y, a_p[, a_z]) in the paper's units: Box(action_low, action_high), (act_dim,)."""
    low = np.array(config.action_low, dtype=np.float32)
    high = np.array(config.action_high, dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def state_space(config: RelayConfig) -> spaces.Box:
    """The global state: Box(0, 1, (state_dim,), float32)."""
    return spaces.Box(0.0, 1.0, (config.state_dim,), np.float32)


def as_actions(actions, shape: tuple[int, ...], what: str = "action") -> np.ndarray:
    """`actions` (array-like or CPU tensor) as float32 of exactly `shape`; no broadcasting."""
    a = np.asarray(actions, dtype=np.float32)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape} (a_x, a_y, a_p[, a_z] per UAV), got {a.shape}")
    return a


def numpy_views(res: StepResult) -> dict[str, np.ndarray]:
    """Zero-copy NumPy views of a CPU RelayEnv's step buffers: obs, state, reward,
    terminated, truncated and every info key (W leading). Overwritten by the next step."""
    views = {"obs": res.obs, "state": res.state, "reward": res.reward,
             "terminated": res.terminated, "truncated": res.truncated, **res.info}
    return {k: t.numpy() for k, t in views.items()}


def step_metrics(v: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """This step's metrics per world: float64 / int64 arrays (W,), i.e. the dtypes Gymnasium
    gives Python floats and ints when it batches infos."""
    out = {k: v[k].astype(np.float64) for k in STEP_FLOAT_KEYS}
    out.update({k: v[k].astype(np.int64) for k in STEP_INT_KEYS})
    return out


def episode_metrics(v: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Totals of the episode that just ended, per world (valid where v["done"]): arrays (W,)."""
    out = {"episode_return": v["episode_return"].astype(np.float64)}
    for k, name in enumerate(TERM_NAMES):
        out[f"episode_{name}"] = v["episode_terms"][:, k].astype(np.float64)
    for name in ("coverage", "connectivity", "energy_mah", "nfz_violations"):
        out[f"episode_{name}"] = v[f"episode_{name}"].astype(np.float64)
    out["episode_length"] = v["episode_length"].astype(np.int64)
    return out


def scalars(metrics: dict[str, np.ndarray], w: int) -> dict[str, float | int]:
    """World `w`'s entries as Python floats / ints."""
    return {k: a[w].item() for k, a in metrics.items()}


def fresh_seed(rng: np.random.Generator) -> int:
    """A simulator seed (32 bits: RelayEnv keeps only the low 32 bits of a seed)."""
    return int(rng.integers(2**32))
