"""Helpers of the reference tests (tests/ is on sys.path under pytest: `from reference_helpers import ...`)."""

from __future__ import annotations

import numpy as np
import torch

from tirelay.reference import ReferenceEnv


def hover(env: ReferenceEnv, power_dbm: float = 30.0) -> torch.Tensor:
    a = torch.zeros(env.num_worlds, env.config.n_uavs, 3)
    a[..., 2] = power_dbm
    return a


def random_actions(env: ReferenceEnv, gen: torch.Generator) -> torch.Tensor:
    cfg = env.config
    u = torch.rand(env.num_worlds, cfg.n_uavs, 3, generator=gen)
    low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
    return low + u * (high - low)


def place(env: ReferenceEnv, w: int, uav_xy=None, zones=None) -> None:
    """Hand-build a geometry: UAV positions (N, 2) and present zones (k, 3) of world w."""
    if uav_xy is not None:
        env._uav_pos[w] = np.asarray(uav_xy, np.float32)
    if zones is not None:
        zones = np.asarray(zones, np.float32).reshape(-1, 3)
        env._nfz[w] = 0.0
        env._nfz[w, : len(zones)] = zones
        env._nfz_count[w] = len(zones)


def still_world(cfg, uav_xy, gp_xy, seed: int = 0) -> ReferenceEnv:
    """One reference world with hand-placed UAVs and GPs that do not move, no zones."""
    env = ReferenceEnv(cfg, 1, seed=seed)
    place(env, 0, uav_xy=uav_xy, zones=np.zeros((0, 3)))
    env._gp_pos[0] = np.asarray(gp_xy, np.float32)
    env._gp_vel[0] = 0.0
    env._gp_speed[0] = 0.0
    return env
