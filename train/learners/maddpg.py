"""MADDPG (Lowe et al., 2017) on the batched RelayEnv: deterministic decentralised actors,
a centralised critic, target networks, Gaussian exploration with a decaying std.

- Actors μ_i(o_i) = tanh(MLP(o_i)), one per UAV and replica, on the UAV's own observation.
- One critic Q(s, a_1..a_N) per replica. Lowe's MADDPG gives every agent its own critic
  Q_i(s, a) trained on its own reward; here the reward is the team's, so the N critics
  would have the same inputs and the same targets and learn the same function: one
  critic per replica costs 1/N and loses nothing.
- Critic: y = r + γ (1 - terminated) Q'(s', μ'(o')), where `terminated` is the world's
  (all UAVs dead: the team value ends there) and a truncated world bootstraps from its
  final state. UAVs dead at a step's start act on nothing, so their action slot is zero
  in every critic input (next state: those dead after the step).
- Actor i: maximise Q(s, a_1 .. μ_i(o_i) .. a_N) with the other agents' actions from the
  buffer (Lowe's update), averaged over the transitions where UAV i was alive (a dead
  UAV's action changes nothing, so it gives no gradient).
- Exploration: μ(o) + N(0, σ²) clipped to the box, σ decaying linearly from `noise_std`
  to `noise_std_end` over the first `noise_decay` of the budget, after `warmup_steps` of
  uniform random actions.
"""

from __future__ import annotations

import copy

import torch

from tirelay.train.learners.optim import FlatAdam
from tirelay.train.learners.offpolicy import OffPolicyLearner, explained_variance, joint_action, masked_mean, td_target
from tirelay.train.networks.offpolicy_nets import QCritic, TanhActor, soft_update


def noise_std(tc, world_steps: int) -> float:
    """Exploration std after `world_steps` world-steps of a replica (linear decay, then flat)."""
    frac = min(1.0, world_steps / max(1.0, tc.noise_decay * tc.steps))
    return tc.noise_std + (tc.noise_std_end - tc.noise_std) * frac


def make_actor(seeds: int, env_config, tc) -> TanhActor:
    return TanhActor(seeds, env_config.n_uavs, env_config.obs_dim, tc.hidden, tc.layers, tc.net_activation,
                     env_config.act_dim)


class MADDPG(OffPolicyLearner):
    """S replicas of MADDPG; see the module docstring."""

    def build(self) -> None:
        tc, S, N = self.tc, self.S, self.N
        self.actor = make_actor(S, self.env_config, tc)
        self.critic = QCritic(S, 1, self.Ds, self.A * N, tc.hidden, tc.layers, tc.net_activation)
        self.init_replicas(self.actor, self.critic)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = FlatAdam(self.actor.parameters(), lr=tc.pi_lr, eps=tc.adam_eps)
        self.critic_opt = FlatAdam(self.critic.parameters(), lr=tc.q_lr, eps=tc.adam_eps)
        self._eye = torch.eye(N, dtype=torch.bool)

    def explore_std(self) -> float:
        return noise_std(self.tc, self.env_steps)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        self.actor.explore_std = self.explore_std()
        return super().act(obs)

    def _nets(self) -> dict:
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target,
                "critic_target": self.critic_target, "actor_opt": self.actor_opt, "critic_opt": self.critic_opt}

    def _optimizers(self):
        return [(self.actor_opt, self.tc.pi_lr), (self.critic_opt, self.tc.q_lr)]

    def _policy(self, actor: TanhActor, obs: torch.Tensor) -> torch.Tensor:
        """obs (S, B, N, D) -> deterministic actions (S, B, N, A)."""
        S, B, N, D = obs.shape
        return actor.mean(obs.transpose(1, 2).reshape(S * N, B, D)).view(S, N, B, self.A).transpose(1, 2)

    @torch.no_grad()
    def td_targets(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """(S, B) y = r + γ (1 - world terminated) Q'(s', μ'(o')), dead UAVs' slots zero."""
        a_next = self._policy(self.actor_target, batch["next_obs"])
        q_next = self.critic_target(batch["next_state"], joint_action(a_next, ~batch["terminated"]))[:, 0]
        return td_target(batch["reward"], batch["terminated"].all(-1), q_next, self.tc.gamma)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        tc, S, N = self.tc, self.S, self.N
        state, alive = batch["state"], batch["alive"]
        B = state.shape[1]
        y = self.td_targets(batch)

        q = self.critic(state, joint_action(batch["action"], alive))[:, 0]
        critic_loss = 0.5 * ((q - y) ** 2).mean(1)  # (S,)
        # each loss reaches all of its network's parameters: backward adds straight into FlatAdam's buffer
        self.critic_opt.zero_grad_views()
        critic_loss.sum().backward()
        gn_c = self.critic_opt.clip_group(0, tc.max_grad_norm)
        self.critic_opt.step()

        # actor i's joint action: its own μ_i(o_i), the others' from the buffer -> (S, N*B, N*A)
        mu = self._policy(self.actor, batch["obs"])  # (S, B, N, A)
        own = self._eye.view(1, N, 1, N, 1)
        joint = torch.where(own, mu[:, None], batch["action"][:, None])  # (S, N_i, B, N, A)
        joint = joint_action(joint, alive[:, None].expand(S, N, B, N)).reshape(S, N * B, self.A * N)
        states = state[:, None].expand(S, N, B, state.shape[-1]).reshape(S, N * B, -1)
        self.critic.requires_grad_(False)  # the actor step moves the actors only
        q_pi = self.critic(states, joint)[:, 0].view(S, N, B)
        self.critic.requires_grad_(True)
        actor_loss = -masked_mean(q_pi, alive.transpose(1, 2), 2)  # (S, N)
        self.actor_opt.zero_grad_views()
        actor_loss.sum().backward()
        gn_a = self.actor_opt.clip_group(0, tc.max_grad_norm)
        self.actor_opt.step()

        soft_update(self.critic_target, self.critic, tc.tau)
        soft_update(self.actor_target, self.actor, tc.tau)
        return {"policy_loss": actor_loss.detach().mean(1), "value_loss": critic_loss.detach(),
                "q_mean": q.detach().mean(1), "explained_var": explained_variance(y, q.detach()),
                "actor_grad_norm": self._per_replica(gn_a), "critic_grad_norm": gn_c}
