"""The PPO losses after the networks: each in one TorchScript call (train/networks/scripted.py),
so that MAPPO's update lanes compute them at once instead of taking turns at Python's lock.

Both take one minibatch part's rows and return per-member sums over them divided by the whole
minibatch's counts, so the parts' losses add up to the minibatch's (MAPPO._loss).
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch

from tirelay.train.networks.nets import _gaussian_entropy, _gaussian_log_prob
from tirelay.train.networks.scripted import scripted


@scripted
def policy_head(act: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor, logp_old: torch.Tensor,
                adv: torch.Tensor, mask: torch.Tensor, weight: Optional[torch.Tensor], cnt: torch.Tensor,
                clip: float, ent_coef: float, entropy: bool) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """PPO's clipped surrogate on (P, m) samples: actions `act` and π's `mean` (P, m, A), log π_old,
    advantages, the 0/1 `mask` of samples in the loss, the mixture's π_old/b `weight` or None;
    per-member means over `cnt` (P,) samples. Returns the loss to minimise (the sum over members,
    minus ent_coef x entropy with `entropy`), and the (P,) policy loss, approx KL and clip fraction."""
    logp = _gaussian_log_prob(act, mean, log_std)
    # the clamp only guards exp() from overflow: a uniform action in π's far tail
    # (eps_correction 'none') can have log π_old < -100; inside ±20 nothing changes
    log_ratio = (logp - logp_old).clamp(-20.0, 20.0)
    ratio = log_ratio.exp()
    surr = -torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv)
    if weight is not None:
        surr = surr * weight
    policy_loss = (surr * mask).sum(1) / cnt  # death masking: only UAVs alive at the step
    loss = policy_loss.sum()
    if entropy:
        loss = loss - ent_coef * _gaussian_entropy(log_std).sum()
    r, lr = ratio.detach(), log_ratio.detach()
    approx_kl = (((r - 1) - lr) * mask).sum(1) / cnt
    clip_frac = (((r - 1).abs() > clip).float() * mask).sum(1) / cnt
    return loss, policy_loss.detach(), approx_kl, clip_frac


@scripted
def value_head(v: torch.Tensor, ret: torch.Tensor, v_old: Optional[torch.Tensor], value_clip: float,
               n_c: int) -> torch.Tensor:
    """(P,) value losses 0.5 (v - R)^2 summed over the part's rows / n_c; clipped around the
    rollout-time values `v_old` when given (value_clip)."""
    value_loss = (v - ret) ** 2
    if v_old is not None:
        value_loss = torch.max(value_loss, (v_old + (v - v_old).clamp(-value_clip, value_clip) - ret) ** 2)
    return 0.5 * value_loss.sum(1) / n_c
