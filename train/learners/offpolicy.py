"""What MADDPG and MASAC share: acting in the batched env, the replay buffer, and the bookkeeping
that makes them drop-in learners for the trainer (iterate / state_dict / episode metrics).

One iteration = `rollout_steps` env steps of every world (T x Wr world-steps per
replica, as for MAPPO). After each env step the transitions of all worlds go into the
replay buffer and, once `warmup_steps` of uniform random actions are done, the learner
runs its gradient updates: `updates_per_step` per env step, fractions carried over.
Every random draw of replica s (warm-up actions, exploration noise, minibatch indices,
reparameterisation noise) comes from its own generator, and losses are sums of
per-replica means, so replica s of a population trains like a solo run with `seed + s`.

Shapes (S replicas, N UAVs, Wr worlds per replica, B transitions per replica, A = act_dim):
    env world w = s * Wr + j is world j of replica s
    batch fields (S, B, ...) as in `replay.ReplayBuffer`
    actor members s * N + i (UAV i of replica s); critics s * K + k
"""

from __future__ import annotations

import math
import time

import torch

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.train.config import TrainConfig
from tirelay.train.learners.population import PopulationLearner
from tirelay.train.learners.replay import ReplayBuffer
from tirelay.train.networks.actions import ActionMap

# off-policy diagnostics, NaN for MAPPO (metrics.csv columns after the LEARN ones)
OFFPOLICY_COLUMNS = ("alpha", "q_mean", "noise_std")
# MAPPO's LEARN columns that an off-policy learner cannot fill
_PPO_ONLY = ("eps", "approx_kl", "clip_frac")


def td_target(reward: torch.Tensor, world_terminated: torch.Tensor, next_value: torch.Tensor,
              gamma: float) -> torch.Tensor:
    """y = r + γ (1 - terminated) V(s'). A truncated world is not terminated: its target
    bootstraps from the value of its final state. All (S, B)."""
    return reward + gamma * (~world_terminated).float() * next_value


def joint_action(actions: torch.Tensor, acting: torch.Tensor) -> torch.Tensor:
    """(S, B, N, A) actions, (S, B, N) bool -> the critic's (S, B, N*A) input, zero for UAVs that do
    not act (dead at the step's start: the env ignores their actions, so Q must not see them)."""
    return (actions * acting[..., None]).flatten(-2)


def masked_mean(x: torch.Tensor, mask: torch.Tensor, dim: int) -> torch.Tensor:
    m = mask.float()
    return (x * m).sum(dim) / m.sum(dim).clamp_min(1.0)


def explained_variance(target: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
    """(S, B) each -> (S,) 1 - Var(target - pred) / Var(target)."""
    return 1 - (target - pred).var(1) / target.var(1).clamp_min(1e-8)


class OffPolicyLearner(PopulationLearner):
    """S replicas of an off-policy actor-critic with their env (S x worlds worlds).

    Subclasses build `self.actor` (P = S x N members with `mean`/`sample`), their critics
    and optimisers in `build()`, and implement `update(batch) -> {name: (S,) tensor}`
    (one gradient step of every network) and `_nets()` for the state dict."""

    timings: dict[str, float]

    def __init__(self, env_config: RelayConfig, tc: TrainConfig) -> None:
        self.env_config, self.tc = env_config, tc
        self.S, self.Wr, self.N, self.T = S, Wr, N, _ = tc.seeds, tc.worlds, env_config.n_uavs, tc.rollout_steps
        self.env = RelayEnv(env_config, S * Wr, seed=tc.seed_list)
        self.D, self.Ds, self.A = D, Ds, A = self.env.obs_dim, self.env.state_dim, env_config.act_dim
        self.gens = [torch.Generator().manual_seed(s) for s in tc.seed_list]
        self.buffer = ReplayBuffer(S, tc.buffer_size, Wr, N, D, Ds, A)
        self.build()
        self.iteration = 0
        self.env_steps = 0  # world-steps per replica so far
        self.updates = 0  # gradient steps so far (the same for every replica)
        self.learn_steps = 0  # env steps (of all worlds) since learning began
        self.action_map = ActionMap(env_config)
        self.timings = {"env": 0.0, "policy": 0.0, "update": 0.0}
        self._t, self._t_env = 0, 0.0  # step of the iteration, env seconds in it

        self._episode_buffers()  # the last iteration's finished episodes, in MAPPO's layout
        # scratch for one env step
        f32 = dict(dtype=torch.float32)
        self._obs = torch.zeros(S, Wr, N, D, **f32)
        self._state = torch.zeros(S, Wr, Ds, **f32)
        self._alive = torch.zeros(S, Wr, N, dtype=torch.bool)
        self._act = torch.zeros(S, Wr, N, A, **f32)
        self._noise = torch.zeros(S, N, Wr, A, **f32)
        self._env_act = torch.zeros(S * Wr, N, A, **f32)

    # ------------------------------------------------------------ subclasses
    def build(self) -> None:
        raise NotImplementedError

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def _nets(self) -> dict:
        """{name: module or optimiser} saved and restored by state_dict / load_state_dict."""
        raise NotImplementedError

    def explore_std(self) -> float:
        """MADDPG's current exploration std (NaN for MASAC)."""
        return math.nan

    def init_replicas(self, *modules) -> None:
        """Each replica's parameters from its own stream (so a replica equals its solo run)."""
        for s, g in enumerate(self.gens):
            for m in modules:
                m.init_replica(s, g)

    # ---------------------------------------------------------------- acting
    @property
    def learning(self) -> bool:
        return self.env_steps >= self.tc.warmup_steps

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (S, Wr, N, D) -> behaviour actions (S, Wr, N, A) in [-1, 1]: uniform during warm-up,
        else the actors' exploration (`explore`: MADDPG's μ + noise, MASAC's samples)."""
        S, Wr, N, A = self.S, self.Wr, self.N, self.A
        if not self.learning:
            for s, g in enumerate(self.gens):
                torch.rand((Wr, N, A), generator=g, out=self._act[s])
            return self._act.mul_(2.0).sub_(1.0)
        for s, g in enumerate(self.gens):
            torch.randn((N, Wr, A), generator=g, out=self._noise[s])
        x = obs.transpose(1, 2).reshape(S * N, Wr, -1)  # member s*N + i sees UAV i of replica s's worlds
        a = self.actor.explore(x, self._noise.view(S * N, Wr, A))
        return self._act.copy_(a.view(S, N, Wr, A).transpose(1, 2))

    def step(self) -> int:
        """One env step of every world into the buffer; returns the gradient updates now due."""
        S, Wr, N = self.S, self.Wr, self.N
        env, info = self.env, self.env.info
        self._obs.copy_(env.obs.view(S, Wr, N, -1))  # the env overwrites these in step()
        self._state.copy_(env.state.view(S, Wr, -1))
        self._alive.copy_(env.alive.view(S, Wr, N))
        a = self.act(self._obs)
        scaled = self.action_map.box(a)
        self._env_act.view(S, Wr, N, self.A).copy_(scaled)
        t1 = time.perf_counter()
        res = env.step(self._env_act)
        self._t_env += time.perf_counter() - t1
        done = info["done"].view(S, Wr, 1)
        next_obs = torch.where(done[..., None], info["final_obs"].view(S, Wr, N, -1), res.obs.view(S, Wr, N, -1))
        next_state = torch.where(done, info["final_state"].view(S, Wr, -1), res.state.view(S, Wr, -1))
        self.buffer.add(obs=self._obs, state=self._state, action=a, reward=res.reward.view(S, Wr),
                        next_obs=next_obs, next_state=next_state, terminated=res.terminated.view(S, Wr, N),
                        alive=self._alive, truncated=res.truncated.view(S, Wr))
        self._record_episodes(self._t)
        was_learning = self.learning
        self.env_steps += Wr
        if not was_learning:
            return 0
        before = math.floor(self.learn_steps * self.tc.updates_per_step)
        self.learn_steps += 1
        return math.floor(self.learn_steps * self.tc.updates_per_step) - before

    # --------------------------------------------------------------- iterate
    def iterate(self) -> dict[str, torch.Tensor]:
        """T env steps of every world, each followed by its due gradient updates; (S,) metrics."""
        S = self.S
        t_start = time.perf_counter()
        self._t_env, t_update = 0.0, 0.0
        for opt, base in self._optimizers():
            for group in opt.param_groups:
                group["lr"] = base * self._lr_frac()
        sums: dict[str, torch.Tensor] = {}
        n_updates = 0
        for t in range(self.T):
            self._t = t
            due = self.step()
            t0 = time.perf_counter()
            for _ in range(due):
                batch = self.buffer.sample(self.tc.batch_size, self.gens)
                stats = self.update(batch)
                for k, v in stats.items():
                    sums[k] = sums.get(k, 0.0) + v.detach()
                n_updates += 1
                self.updates += 1
            t_update += time.perf_counter() - t0
        self.iteration += 1
        self.updated = n_updates > 0
        out = self.episode_metrics()
        nan = torch.full((S,), math.nan)
        for k in ("policy_loss", "value_loss", "entropy", "explained_var", "actor_grad_norm",
                  "critic_grad_norm", "alpha", "q_mean", *_PPO_ONLY):
            out[k] = sums[k] / n_updates if k in sums else nan.clone()
        out["noise_std"] = torch.full((S,), self.explore_std() if self.learning else math.nan)
        self.timings["env"] += self._t_env
        self.timings["update"] += t_update
        self.timings["policy"] += time.perf_counter() - t_start - self._t_env - t_update
        return out

    def watched(self) -> dict[str, list[torch.Tensor]]:
        return {k: list(v.parameters()) for k, v in self._nets().items() if not isinstance(v, torch.optim.Optimizer)}

    def _optimizers(self) -> list[tuple[torch.optim.Optimizer, float]]:
        """(optimiser, base learning rate) pairs that anneal_lr scales."""
        raise NotImplementedError

    # ------------------------------------------------------------ state dict
    def state_dict(self) -> dict:
        return {**{k: v.state_dict() for k, v in self._nets().items()},
                "replay": self.buffer.state_dict(), "generators": [g.get_state() for g in self.gens],
                "iteration": self.iteration, "env_steps": self.env_steps, "updates": self.updates,
                "learn_steps": self.learn_steps,
                "env": self.env.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        for k, v in self._nets().items():
            v.load_state_dict(d[k])
        self.buffer.load_state_dict(d["replay"])
        for g, st in zip(self.gens, d["generators"], strict=True):
            g.set_state(st)
        self.iteration, self.env_steps = int(d["iteration"]), int(d["env_steps"])
        self.updates, self.learn_steps = int(d["updates"]), int(d["learn_steps"])
        self.env.load_state_dict(d["env"])
