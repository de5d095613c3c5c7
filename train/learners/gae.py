"""Generalised advantage estimation with termination and truncation kept apart."""

from __future__ import annotations

import torch


def gae(rewards: torch.Tensor, values: torch.Tensor, next_values: torch.Tensor, done: torch.Tensor,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns over a rollout, time on dim -2: tensors (..., T, W).

    `next_values[t]` is the value of what follows step t: V(s_{t+1}) inside an episode,
    V(final_state) where the episode was truncated at t, and 0 where it terminated (every
    UAV dead). `done[t]` (episode ended at t, either way) cuts the GAE recursion, so no
    advantage leaks across the same-step autoreset.

        δ_t = r_t + γ next_values_t - V_t,   A_t = δ_t + γλ (1 - done_t) A_{t+1},   R_t = A_t + V_t
    """
    T = rewards.shape[-2]
    delta = rewards + gamma * next_values - values
    carry = (gamma * lam) * (~done).to(values.dtype)
    adv = torch.empty_like(delta)
    last = torch.zeros_like(delta[..., 0, :])
    for t in range(T - 1, -1, -1):
        last = delta[..., t, :] + carry[..., t, :] * last
        adv[..., t, :] = last
    return adv, adv + values


def next_values_for(values: torch.Tensor, bootstrap: torch.Tensor, final_values: torch.Tensor,
                    truncated: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
    """next_values for `gae`: values (..., T, W) of s_0..s_{T-1}, bootstrap (..., W) = V(s_T),
    final_values (..., T, W) = V(final_state) (read only where truncated)."""
    nxt = torch.cat([values[..., 1:, :], bootstrap[..., None, :]], dim=-2)
    nxt = torch.where(truncated, final_values, nxt)
    return torch.where(terminated, torch.zeros_like(nxt), nxt)
