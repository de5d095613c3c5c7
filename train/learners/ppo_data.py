"""MAPPO's per-iteration data: the rollout buffers `MAPPO.collect` fills and the training batch
the PPO epochs read (their own module, so that the lane processes, `mappo_lanes.py`, place the
same tensors in shared memory)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import torch


class Batch(NamedTuple):
    """One iteration's training data, flat per population member (row p = member p)."""

    obs: torch.Tensor  # (P_a, B_a, obs_dim)
    act: torch.Tensor  # (P_a, B_a, A) normalised actions as taken
    logp: torch.Tensor  # (P_a, B_a) log π_old(a)
    adv: torch.Tensor  # (P_a, B_a) normalised advantages
    mask: torch.Tensor  # (P_a, B_a) 1 where the sample enters the policy loss
    weight: torch.Tensor | None  # (P_a, B_a) π_old/b for eps_correction 'mixture'
    state: torch.Tensor  # (S, B_c, state_dim)
    ret: torch.Tensor  # (S*C, B_c) normalised returns
    v_old: torch.Tensor  # (S*C, B_c) normalised rollout-time values
    explained: torch.Tensor  # (S,) explained variance of the rollout-time values

@dataclass
class Rollout:
    """One iteration's rollout, every tensor with the replica first (S replicas, N UAVs,
    T steps, Wr worlds per replica); filled in place by `MAPPO.collect`."""

    obs: torch.Tensor  # (S, N, T, Wr, obs_dim) what each UAV saw
    act: torch.Tensor  # (S, N, T, Wr, A) normalised actions as taken (after ε replacement)
    mean: torch.Tensor  # (S, N, T, Wr, A) π's mean at each step
    logp: torch.Tensor  # (S, N, T, Wr) log π_old(a)
    logb: torch.Tensor  # (S, N, T, Wr) log of the behaviour density (eps_correction 'mixture')
    alive: torch.Tensor  # (S, N, T, Wr) bool: the UAV acted in this step
    replaced: torch.Tensor  # (S, N, T, Wr) bool: its action was a uniform box draw
    noise: torch.Tensor  # (S, N, T, Wr, A) the Gaussian draws of the step
    coin: torch.Tensor  # (S, N, T, Wr) the ε coin draws
    unif: torch.Tensor  # (S, N, T, Wr, A) the uniform replacement draws
    state: torch.Tensor  # (S, T + 1, Wr, state_dim) global state before each step, and after the last
    final_state: torch.Tensor  # (S, T, Wr, state_dim) the finished episode's last state (where done)
    reward: torch.Tensor  # (S, T, Wr) the team reward
    truncated: torch.Tensor  # (S, T, Wr) bool: the episode hit max_steps in this step
    eps_t: torch.Tensor  # (T,) ε of each step

    # fields with the worlds in dim 3 (agent data) and in dim 2 (world data); eps_t has none
    AGENT_FIELDS = ("obs", "act", "mean", "logp", "logb", "alive", "replaced", "noise", "coin", "unif")
    WORLD_FIELDS = ("state", "final_state", "reward", "truncated")

    def worlds(self, j0: int, j1: int) -> "Rollout":
        """Views of worlds j0..j1-1 of every replica (a lane's columns)."""
        cut = {f: getattr(self, f)[:, :, :, j0:j1] for f in self.AGENT_FIELDS}
        cut.update({f: getattr(self, f)[:, :, j0:j1] for f in self.WORLD_FIELDS})
        return Rollout(**cut, eps_t=self.eps_t)

    def fields(self) -> dict[str, torch.Tensor]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def zeros(cls, S: int, N: int, T: int, Wr: int, D: int, Ds: int, A: int) -> "Rollout":
        f32, b = dict(dtype=torch.float32), dict(dtype=torch.bool)
        agent = (S, N, T, Wr)
        return cls(obs=torch.zeros(*agent, D, **f32), act=torch.zeros(*agent, A, **f32),
                   mean=torch.zeros(*agent, A, **f32), logp=torch.zeros(agent, **f32),
                   logb=torch.zeros(agent, **f32), alive=torch.zeros(agent, **b), replaced=torch.zeros(agent, **b),
                   noise=torch.zeros(*agent, A, **f32), coin=torch.zeros(agent, **f32),
                   unif=torch.zeros(*agent, A, **f32), state=torch.zeros(S, T + 1, Wr, Ds, **f32),
                   final_state=torch.zeros(S, T, Wr, Ds, **f32), reward=torch.zeros(S, T, Wr, **f32),
                   truncated=torch.zeros(S, T, Wr, **b), eps_t=torch.zeros(T, **f32))
