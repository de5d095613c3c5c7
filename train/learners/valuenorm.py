"""ValueNorm (MAPPO, Yu et al. 2022): critics learn returns normalised by a debiased running mean/std."""

from __future__ import annotations

import torch


class ValueNorm:
    """One running mean/variance per critic member (P,). Statistics move by exponential
    averaging with weight `beta`, debiased like Adam so early estimates are not pulled to 0."""

    def __init__(self, pop: int, beta: float = 0.99999, var_min: float = 1e-2, enabled: bool = True) -> None:
        self.beta, self.var_min, self.enabled = beta, var_min, enabled
        self.mean_ = torch.zeros(pop, dtype=torch.float64)
        self.mean_sq = torch.zeros(pop, dtype=torch.float64)
        self.debias = torch.zeros(pop, dtype=torch.float64)

    def stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean (P,), std (P,)) float32; (0, 1) before the first update or when disabled."""
        if not self.enabled:
            ones = torch.ones_like(self.mean_, dtype=torch.float32)
            return torch.zeros_like(ones), ones
        d = self.debias.clamp_min(1e-5)
        mean = self.mean_ / d
        var = (self.mean_sq / d - mean * mean).clamp_min(self.var_min)
        started = self.debias > 0
        mean = torch.where(started, mean, torch.zeros_like(mean))
        std = torch.where(started, var.sqrt(), torch.ones_like(var))
        return mean.float(), std.float()

    def update(self, x: torch.Tensor) -> None:
        """x: (P, ...) a batch of returns per member."""
        if not self.enabled:
            return
        x = x.reshape(x.shape[0], -1).double()
        b = self.beta
        self.mean_.mul_(b).add_(x.mean(1), alpha=1 - b)
        self.mean_sq.mul_(b).add_((x * x).mean(1), alpha=1 - b)
        self.debias.mul_(b).add_(1 - b)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats()
        shape = (-1,) + (1,) * (x.dim() - 1)
        return (x - mean.view(shape)) / std.view(shape)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats()
        shape = (-1,) + (1,) * (x.dim() - 1)
        return x * std.view(shape) + mean.view(shape)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"mean": self.mean_.clone(), "mean_sq": self.mean_sq.clone(), "debias": self.debias.clone()}

    def load_state_dict(self, d: dict[str, torch.Tensor]) -> None:
        self.mean_.copy_(d["mean"])
        self.mean_sq.copy_(d["mean_sq"])
        self.debias.copy_(d["debias"])
