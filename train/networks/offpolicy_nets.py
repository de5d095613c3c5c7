"""Networks of the off-policy baselines (MADDPG, MASAC), on the population MLPs of `nets.py`.

Actors are one per UAV and replica (P = S x N, member s*N + i is UAV i of replica s) and
act on the UAV's own observation; every action lives in the normalised box [-1, 1]^act_dim.
Critics are centralised Q(state, joint action), K per replica (K = 2 for MASAC's twin
critics), member s*K + k. An actor's `mean(obs)` is its deterministic action, already in
the box, so `checkpoint.TrainedPolicy` can drive either kind like a MAPPO actor.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from tirelay.train.networks.nets import PopMLP, gaussian_log_prob

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # MASAC's log-std range (CleanRL's), reached smoothly through tanh
LOG_2 = math.log(2.0)


class _PopActor(nn.Module):
    """What both actor kinds share: the population layout and initialisation."""

    shared = False  # one network per UAV (no shared-parameter variant for the baselines)

    def __init__(self, seeds: int, n_agents: int, obs_dim: int, hidden: int, layers: int, activation: str,
                 act_dim: int, out_dim: int) -> None:
        super().__init__()
        self.seeds, self.n_agents, self.obs_dim, self.act_dim = seeds, n_agents, obs_dim, act_dim
        self.pop = seeds * n_agents
        self.mlp = PopMLP(self.pop, [obs_dim] + [hidden] * layers + [out_dim], activation)

    def init_replica(self, s: int, gen: torch.Generator) -> None:
        for p in range(s * self.n_agents, (s + 1) * self.n_agents):
            self.mlp.init_member(p, gen, out_gain=0.01)  # near-zero first actions: no UAV starts at a wall

    def explore(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def sample(self, obs: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """Behaviour actions (P, B, act_dim) with noise from `gen` (stochastic evaluation)."""
        P, B, _ = obs.shape
        return self.explore(obs, torch.randn((P, B, self.act_dim), generator=gen))


class TanhActor(_PopActor):
    """MADDPG's deterministic policies μ(o) = tanh(MLP(o)). `explore_std` is the Gaussian
    exploration noise `sample` adds (the learner keeps it on its schedule)."""

    def __init__(self, seeds: int, n_agents: int, obs_dim: int, hidden: int, layers: int, activation: str,
                 act_dim: int = 3, explore_std: float = 0.1) -> None:
        super().__init__(seeds, n_agents, obs_dim, hidden, layers, activation, act_dim, out_dim=act_dim)
        self.explore_std = explore_std

    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (P, B, obs_dim) -> deterministic actions (P, B, act_dim) in [-1, 1]."""
        return torch.tanh(self.mlp(obs))

    def explore(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """μ(o) + explore_std · noise, clipped to the box (MADDPG's behaviour policy); noise ~ N(0, I)."""
        return (self.mean(obs) + self.explore_std * noise).clamp(-1.0, 1.0)


class SquashedGaussianActor(_PopActor):
    """MASAC's policies: a = tanh(u), u ~ N(m(o), diag σ(o)²), both heads from one MLP."""

    def __init__(self, seeds: int, n_agents: int, obs_dim: int, hidden: int, layers: int, activation: str,
                 act_dim: int = 3) -> None:
        super().__init__(seeds, n_agents, obs_dim, hidden, layers, activation, act_dim, out_dim=2 * act_dim)

    def dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (P, B, obs_dim) -> (mean of u, log σ), each (P, B, act_dim)."""
        out = self.mlp(obs)
        mu, raw = out[..., :self.act_dim], out[..., self.act_dim:]
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw) + 1.0)
        return mu, log_std

    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic actions tanh(m(o)), (P, B, act_dim)."""
        return torch.tanh(self.dist(obs)[0])

    def rsample(self, obs: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised actions and their log-densities: noise (P, B, act_dim) ~ N(0, I) ->
        (a (P, B, act_dim), log π(a|o) (P, B)), with tanh's change-of-variables correction."""
        mu, log_std = self.dist(obs)
        u = mu + log_std.exp() * noise
        return torch.tanh(u), squashed_gaussian_log_prob(u, mu, log_std)

    def explore(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Sampled actions tanh(m + σ · noise), noise (P, B, act_dim) ~ N(0, I)."""
        mu, log_std = self.dist(obs)
        return torch.tanh(mu + log_std.exp() * noise)


def squashed_gaussian_log_prob(u: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log-density of a = tanh(u), u ~ N(mu, σ²) per dim, summed over the last dim:
    log N(u) - Σ log(1 - tanh(u)²), the correction written stably as 2 (log 2 - u - softplus(-2u))."""
    return gaussian_log_prob(u, mu, log_std) - (2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)


class QCritic(nn.Module):
    """K centralised Q(state, joint action) per replica: members s*K + k."""

    def __init__(self, seeds: int, k: int, state_dim: int, joint_act_dim: int, hidden: int, layers: int,
                 activation: str) -> None:
        super().__init__()
        self.seeds, self.k = seeds, k
        self.pop = seeds * k
        self.mlp = PopMLP(self.pop, [state_dim + joint_act_dim] + [hidden] * layers + [1], activation)

    def init_replica(self, s: int, gen: torch.Generator) -> None:
        for p in range(s * self.k, (s + 1) * self.k):
            self.mlp.init_member(p, gen, out_gain=1.0)

    def forward(self, state: torch.Tensor, joint_action: torch.Tensor) -> torch.Tensor:
        """state (S, B, Ds), joint_action (S, B, N*act_dim) -> Q (S, K, B)."""
        S, B = state.shape[:2]
        x = torch.cat([state, joint_action], -1)
        if self.k > 1:
            x = x[:, None].expand(S, self.k, B, x.shape[-1]).reshape(S * self.k, B, x.shape[-1])
        return self.mlp(x).view(S, self.k, B)


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """Polyak averaging θ' <- τ θ + (1 - τ) θ' for every parameter."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), tau)
