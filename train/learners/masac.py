"""MASAC: soft actor-critic with decentralised squashed-Gaussian actors and centralised twin critics.

- Actors π_i(a|o_i): a = tanh(u), u ~ N(m(o_i), σ(o_i)²), one per UAV and replica; log π
  carries tanh's change-of-variables correction (`offpolicy_nets.squashed_gaussian_log_prob`).
- Twin critics Q_1, Q_2(s, a_1..a_N) per replica (one pair: the reward is the team's, see
  maddpg.py), with Polyak-averaged targets; clipped double-Q in the target:
      y = r + γ (1 - terminated) (min_k Q'_k(s', a') - Σ_i α_i log π_i(a'_i|o'_i)),  a' ~ π(o')
  `terminated` is the world's (all UAVs dead); truncated worlds bootstrap from their final
  state; UAVs dead at s' take no action and add no entropy, and their critic slot is zero.
- Actors: minimise E[Σ_i alive_i α_i log π_i(a_i|o_i) - min_k Q_k(s, a)] with every UAV's
  action resampled from its current policy (the joint soft policy improvement step).
- Temperatures α_i (one per UAV and replica, log-parameterised) follow the automatic
  entropy rule: minimise -log α_i (log π_i + target_entropy), so α_i rises while the
  policy's entropy is below `target_entropy` and falls while it is above.
"""

from __future__ import annotations

import copy
import math

import torch

from tirelay.train.learners.optim import FlatAdam
from tirelay.train.learners.offpolicy import OffPolicyLearner, explained_variance, joint_action, masked_mean, td_target
from tirelay.train.networks.offpolicy_nets import QCritic, SquashedGaussianActor, soft_update


def make_actor(seeds: int, env_config, tc) -> SquashedGaussianActor:
    return SquashedGaussianActor(seeds, env_config.n_uavs, env_config.obs_dim, tc.hidden, tc.layers,
                                 tc.net_activation, env_config.act_dim)


def alpha_loss(log_alpha: torch.Tensor, log_prob: torch.Tensor, mask: torch.Tensor, target_entropy: float
               ) -> torch.Tensor:
    """(S, N) temperatures' loss -log α (log π + target) averaged over the live samples;
    log_prob and mask (S, B, N)."""
    return -(log_alpha * masked_mean((log_prob + target_entropy).detach(), mask, 1))


class MASAC(OffPolicyLearner):
    """S replicas of MASAC; see the module docstring."""

    def build(self) -> None:
        tc, S, N = self.tc, self.S, self.N
        self.actor = make_actor(S, self.env_config, tc)
        self.critic = QCritic(S, 2, self.Ds, self.A * N, tc.hidden, tc.layers, tc.net_activation)
        self.init_replicas(self.actor, self.critic)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.nn.Parameter(torch.full((S, N), math.log(tc.alpha_init)))
        self.actor_opt = FlatAdam(self.actor.parameters(), lr=tc.pi_lr, eps=tc.adam_eps)
        self.critic_opt = FlatAdam(self.critic.parameters(), lr=tc.q_lr, eps=tc.adam_eps)
        self.alpha_opt = FlatAdam([self.log_alpha], lr=tc.alpha_lr, eps=tc.adam_eps)

    def _nets(self) -> dict:
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target,
                "log_alpha": _ParamHolder(self.log_alpha), "actor_opt": self.actor_opt,
                "critic_opt": self.critic_opt, "alpha_opt": self.alpha_opt}

    def _optimizers(self):
        return [(self.actor_opt, self.tc.pi_lr), (self.critic_opt, self.tc.q_lr), (self.alpha_opt, self.tc.alpha_lr)]

    def _draw_noise(self, B: int) -> torch.Tensor:
        """(S*N, B, A) standard normals, replica s's rows from its own generator."""
        S, N, A = self.S, self.N, self.A
        noise = torch.empty(S, N, B, A)
        for s, g in enumerate(self.gens):
            torch.randn((N, B, A), generator=g, out=noise[s])
        return noise.view(S * N, B, A)

    def _policy(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (S, B, N, D) -> sampled actions (S, B, N, A) and log π (S, B, N)."""
        S, B, N, D = obs.shape
        a, logp = self.actor.rsample(obs.transpose(1, 2).reshape(S * N, B, D), self._draw_noise(B))
        return a.view(S, N, B, self.A).transpose(1, 2), logp.view(S, N, B).transpose(1, 2)

    @torch.no_grad()
    def td_targets(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """(S, B) y = r + γ (1 - world terminated) (min_k Q'_k(s', a') - Σ_i live α_i log π_i(a'_i)), a' ~ π."""
        alpha = self.log_alpha.exp()  # (S, N)
        next_alive = ~batch["terminated"]
        a_next, logp_next = self._policy(batch["next_obs"])
        q_next = self.critic_target(batch["next_state"], joint_action(a_next, next_alive)).min(1).values
        soft_next = q_next - (alpha[:, None] * logp_next * next_alive).sum(-1)
        return td_target(batch["reward"], batch["terminated"].all(-1), soft_next, self.tc.gamma)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        tc = self.tc
        state, alive = batch["state"], batch["alive"]
        alpha = self.log_alpha.detach().exp()  # (S, N)
        y = self.td_targets(batch)

        q = self.critic(state, joint_action(batch["action"], alive))  # (S, 2, B)
        critic_loss = 0.5 * ((q - y[:, None]) ** 2).mean(2).sum(1)  # (S,)
        # each loss reaches all of its network's parameters: backward adds straight into FlatAdam's buffer
        self.critic_opt.zero_grad_views()
        critic_loss.sum().backward()
        gn_c = self.critic_opt.clip_group(0, tc.max_grad_norm)
        self.critic_opt.step()

        a_pi, logp = self._policy(batch["obs"])
        self.critic.requires_grad_(False)  # the actor step moves the actors only
        q_pi = self.critic(state, joint_action(a_pi, alive)).min(1).values  # (S, B)
        self.critic.requires_grad_(True)
        actor_loss = ((alpha[:, None] * logp * alive).sum(-1) - q_pi).mean(1)  # (S,)
        self.actor_opt.zero_grad_views()
        actor_loss.sum().backward()
        gn_a = self.actor_opt.clip_group(0, tc.max_grad_norm)
        self.actor_opt.step()

        a_loss = alpha_loss(self.log_alpha, logp, alive, tc.target_entropy)
        self.alpha_opt.zero_grad_views()
        a_loss.sum().backward()
        self.alpha_opt.step()

        soft_update(self.critic_target, self.critic, tc.tau)
        q1 = q[:, 0].detach()
        return {"policy_loss": actor_loss.detach(), "value_loss": critic_loss.detach(),
                "entropy": -masked_mean(logp.detach(), alive, 1).mean(1), "alpha": alpha.mean(1),
                "q_mean": q1.mean(1), "explained_var": explained_variance(y, q1),
                "actor_grad_norm": self._per_replica(gn_a), "critic_grad_norm": self._per_replica(gn_c)}


class _ParamHolder:
    """state_dict / load_state_dict for a bare parameter (the temperatures)."""

    def __init__(self, p: torch.nn.Parameter) -> None:
        self.p = p

    def parameters(self) -> list[torch.nn.Parameter]:
        return [self.p]

    def state_dict(self) -> torch.Tensor:
        return self.p.detach().clone()

    def load_state_dict(self, v: torch.Tensor) -> None:
        with torch.no_grad():
            self.p.copy_(v)
