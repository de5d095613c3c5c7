"""A zone shield (`--shield`): the policy's move, projected out of the no-fly zones it can see.

Safe-RL "shielding" (Alshiekh et al. 2018; a safety layer as in Dalal et al. 2018): each UAV's
planned position, own position + move, is pushed onto the rim (+ a margin) of every zone in its
observation that it would end inside, the projection the heuristic uses. It reads only the UAV's
own observation, so execution stays decentralised; it is part of the policy (training rollouts,
the evaluation curve, `tirelay eval` and `tirelay render` all apply it), while PPO's densities
stay those of the Gaussian's own sample, so to the learner the shield is part of the environment.

Why: learned policies park UAVs just inside zone rims (at 0.86-0.97 of the radius), paying the
penalty every step, because a step-function penalty gives the Gaussian policy no precise
boundary to learn (docs/strong-recipe.md).
"""

from __future__ import annotations

import torch

from tirelay.config import RelayConfig
from tirelay.spec import obs_segments

MARGIN = 0.01  # map units beyond the rim (the heuristic's nfz_margin)


def orbit_moves(obs: torch.Tensor, act: torch.Tensor, cfg: RelayConfig) -> torch.Tensor:
    """obs (..., N, obs_dim), act (..., N, A) in env units -> act with every move shorter than the hover
    threshold replaced by the heuristic's small orbit step (`--orbit`): a circle of 1.2 x hover_eps
    whose heading turns by 2 rad a step (angle 2 t + i for UAV i, t read from its observation), so
    a UAV that means to stay still pays no hover penalty for a few metres of flight. A Gaussian
    mean cannot represent that orbit (a sign flip every step), and hovering cost the kickstarted
    learners ~5 return (docs/strong-recipe.md)."""
    scale = cfg.uav_speed_scale
    move = act[..., :2]
    short = (move * scale).norm(dim=-1, keepdim=True) < cfg.hover_eps
    t = obs[..., obs_segments(cfg)["time"].start] * cfg.max_steps  # (..., N)
    angle = 2.0 * torch.round(t) + torch.arange(act.shape[-2], dtype=act.dtype)
    orbit = torch.stack([torch.cos(angle), torch.sin(angle)], -1) * (1.2 * cfg.hover_eps / scale)
    return torch.cat([torch.where(short, orbit, move), act[..., 2:]], -1)


def shield_moves(obs: torch.Tensor, act: torch.Tensor, cfg: RelayConfig, margin: float = MARGIN) -> torch.Tensor:
    """obs (..., obs_dim), act (..., A) in env units -> act with its move projected out of the observed zones."""
    seg = obs_segments(cfg)["nfz"]
    if seg.count == 0:
        return act
    own = obs[..., 0:2]
    zones = obs[..., seg.slice].reshape(*obs.shape[:-1], seg.count, 4)
    centre = own[..., None, :] + zones[..., :2]
    radius = zones[..., 2] + margin
    present = zones[..., 3] > 0.5
    scale = cfg.uav_speed_scale
    q = (own + act[..., :2] * scale).clamp(0.0, 1.0)
    for _ in range(2):  # a push out of one zone may land in another
        rel = q[..., None, :] - centre
        d = rel.norm(dim=-1).clamp_min(1e-9)
        inside = (d < radius) & present
        push = rel / d[..., None] * ((radius - d) * inside)[..., None]
        q = (q + push.sum(-2)).clamp(0.0, 1.0)
    move = ((q - own) / scale).clamp(-cfg.move_max, cfg.move_max)
    return torch.cat([move, act[..., 2:]], -1)
