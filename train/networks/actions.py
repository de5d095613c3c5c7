"""From the actor's normalised action to the env's: the box map, the heuristic residual, the zone shield.

Every place that runs a MAPPO actor (training rollouts, the evaluation curve, `tirelay eval` and
`tirelay render`) turns its Gaussian sample or mean into env units here, so the policy is the same
function everywhere. The residual and the shield are part of the policy; PPO's densities stay those
of the Gaussian's own sample (to the learner they are part of the environment).

Residual (`--residual R`; residual policy learning, Silver et al. 2018, Johannink et al. 2019): the
actor's a in [-1, 1]^A corrects the built-in heuristic's *plan*, not its motor command. R x a x (half
the range) shifts the heuristic's target position (map units, half range 0.5), its power (dB, half the
power range) and, with altitude control, its altitude goal (m); the heuristic then flies there as it
always does (full speed, the small orbit that avoids the hover penalty, zone rims, the battery cap).
At initialisation (a ~ 0) the policy is the heuristic, so PPO is judged on what it adds. The base reads
the true world state, as the heuristic does (tirelay/policies.py), so a residual policy is as
centralised as the heuristic it corrects. (A correction of the move itself was tried first: its
deterministic mean parks UAVs where the heuristic's step cancels the correction, and the hover
penalty ate the gain; docs/strong-recipe.md.)
"""

from __future__ import annotations

import torch

from tirelay.config import RelayConfig
from tirelay.policies import HeuristicPolicy
from tirelay.train.networks.shield import orbit_moves, shield_moves


def residual_half_range(cfg: RelayConfig) -> torch.Tensor:
    """(A,) what a = 1 shifts at R = 1: target x, y (map units), power (dB), altitude goal (m)."""
    half = [0.5, 0.5, 0.5 * (cfg.power_max_dbm - cfg.power_min_dbm)]
    if cfg.altitude_control:
        half.append(0.5 * (cfg.alt_max_m - cfg.alt_min_m))
    return torch.tensor(half)


class ActionMap:
    """The actor's normalised actions -> env actions for one env config: built once (the box bounds,
    the residual's scale and heuristic), called every step."""

    def __init__(self, cfg: RelayConfig, shield: bool = False, residual: float = 0.0, orbit: bool = False) -> None:
        self.cfg, self.shield, self.residual, self.orbit = cfg, shield, residual, orbit
        self.low = torch.tensor(cfg.action_low)
        self.span = torch.tensor(cfg.action_high) - self.low
        self.half_range = residual_half_range(cfg) if residual > 0.0 else None
        self.heuristic = HeuristicPolicy(cfg) if residual > 0.0 else None

    @classmethod
    def of_actor(cls, actor, cfg: RelayConfig) -> "ActionMap":
        """The map an actor was trained with (MAPPO's carry `shield`, `residual` and `orbit`; others none)."""
        return cls(cfg, getattr(actor, "shield", False), getattr(actor, "residual", 0.0), getattr(actor, "orbit", False))

    def box(self, a: torch.Tensor) -> torch.Tensor:
        """[-1, 1]^A -> the action box, nothing else."""
        return self.low + (a.clamp(-1.0, 1.0) + 1.0) * 0.5 * self.span

    def __call__(self, a: torch.Tensor, obs: torch.Tensor, env=None) -> torch.Tensor:
        """a (W, N, A) normalised actions, obs (W, N, D) the same UAVs' observations, env the worlds they
        act in (read by the residual's heuristic) -> (W, N, A) actions in env units."""
        if self.residual > 0.0:
            act = self.heuristic(env, shift=self.residual * a.clamp(-1.0, 1.0) * self.half_range)
        else:
            act = self.box(a)
        if self.orbit:
            act = orbit_moves(obs, act, self.cfg)
        if self.shield:
            act = shield_moves(obs, act, self.cfg)
        return act
