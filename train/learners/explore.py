"""Mix-Greedy exploration (the paper's Algorithm 1, lines 7-11) in the normalised action box.

With probability ε a UAV's action is replaced by a uniform draw from the action box
[-1, 1]^A, A = act_dim (its density there is 2^-A: 1/8 for the 3-D action). How the PPO
update treats those actions is the `eps_correction` choice (docs/training.md):

- none:    as if drawn from π (the paper): ratio π_θ(a) / π_old(a).
- mixture: the behaviour density b = ε·U + (1-ε)·π_old. The off-policy ratio
           π_θ/b = (π_θ/π_old)·(π_old/b); the first factor is PPO's clipped trust-region
           ratio, the second a fixed importance weight w = π_old/b ∈ [0, 1/(1-ε)] with
           E_b[w] = 1, so the loss estimates the on-policy one without bias.
- drop:    replaced actions train the critic (they are in the returns) but are left
           out of the policy loss.
"""

from __future__ import annotations

import math

import torch


def replace_actions(actions: torch.Tensor, coin: torch.Tensor, uniform01: torch.Tensor,
                    eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """actions (..., A) from π; coin (...) and uniform01 (..., A) are U[0, 1) draws.
    Returns (actions with each replaced by a uniform box draw where coin < ε, replaced mask)."""
    replaced = coin < eps
    return torch.where(replaced[..., None], uniform01 * 2.0 - 1.0, actions), replaced


def in_box(actions: torch.Tensor) -> torch.Tensor:
    return (actions.abs() <= 1.0).all(-1)


def behaviour_log_prob(logp_pi: torch.Tensor, actions: torch.Tensor, eps: torch.Tensor | float) -> torch.Tensor:
    """log(ε·U(a) + (1-ε)·π(a)) for (...) policy log-densities and (..., A) actions;
    U is 2^-A inside the box and 0 outside (π's samples may leave the box before clipping)."""
    eps = torch.as_tensor(eps, dtype=logp_pi.dtype)
    log_uniform = -actions.shape[-1] * math.log(2.0)
    log_u = torch.where(in_box(actions), torch.tensor(log_uniform, dtype=logp_pi.dtype),
                        torch.tensor(-math.inf, dtype=logp_pi.dtype))
    return torch.logaddexp(torch.log(eps) + log_u, torch.log1p(-eps) + logp_pi)
