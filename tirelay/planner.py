"""The planner: model-predictive control over the true state, on branched worlds.

At every real step, for each of the env's W worlds, the planner tries K candidate plans of
H steps on clones of the world (`RelayEnv.copy_worlds`), all W·K·F clones in one batched
env, and takes the first action of the plan with the best mean return. A plan is the
built-in heuristic's plan under a constant *shift* per UAV (target position, power and, with
altitude control, altitude goal: `HeuristicPolicy(shift=...)`), so the search space is small
(N·A numbers a world) and every plan reacts to the simulated future as the heuristic does.

The shift is searched by the cross-entropy method: each iteration samples K shifts around a
mean, scores them on the clones and refits the mean and spread to the best `elite` fraction.
Candidate 0 is the mean and candidate 1 the zero shift (the heuristic itself), so the search
never starts from worse than the heuristic's own plan. The mean is carried to the next real
step (warm start: the search goes on where it stopped), and restarts at zero in a new episode.

Every candidate of a world is scored on the same F futures (common random numbers: clone
(k, w, f) draws the randomness of world (w, f) of the planning batch, whatever its k), so
candidates are compared on the same fading and GP turns, not on luck. The futures are fresh
at every real step and independent of the real world's randomness: the planner knows the
model and the state, not the future.

Cost: `iterations · K · F · H` simulated world-steps per world per real step (`cost`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from tirelay.config import RelayConfig
from tirelay.policies import HeuristicPolicy
from tirelay.rng import mix32


@dataclass(frozen=True)
class PlannerSettings:
    """The planner's knobs (`tirelay eval --policy planner --plan-...`)."""

    candidates: int = 64
    """K: candidate plans per world and iteration (>= 2: the mean and the heuristic's own plan)."""
    horizon: int = 20
    """H: steps each plan is simulated ahead."""
    iterations: int = 1
    """Cross-entropy iterations per real step (the mean is also carried over from the last step)."""
    elite: float = 0.125
    """Fraction of the candidates the mean and spread are refitted to."""
    futures: int = 1
    """F: simulated futures per plan (its score is the mean return over them)."""
    spread: float = 1.0
    """Scale of the sampling spread (1: 0.05 map units of target, 3 dB of power, 20 m of altitude)."""

    def validate(self) -> None:
        for name, lo in (("candidates", 2), ("horizon", 1), ("iterations", 1), ("futures", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < lo:
                raise ValueError(f"planner {name} must be an integer >= {lo}, got {value!r}")
        if not 0.0 < self.elite <= 1.0:
            raise ValueError(f"planner elite must be a fraction in (0, 1], got {self.elite!r}")
        if not self.spread > 0.0:
            raise ValueError(f"planner spread must be > 0, got {self.spread!r}")

    @property
    def cost(self) -> int:
        """Simulated world-steps per world per real step."""
        return self.iterations * self.candidates * self.futures * self.horizon


class PlannerPolicy:
    """`policy(env)` -> (W, N, A) actions planned on clones of `env`'s worlds (a `RelayEnv`).

    A centralised policy with the true state and the model: an upper-bound reference for
    what any policy can reach on the task, not a deployable controller.
    """

    def __init__(self, config: RelayConfig, seed: int = 0, settings: PlannerSettings | None = None,
                 **knobs) -> None:
        self.settings = s = settings if settings is not None else PlannerSettings(**knobs)
        s.validate()
        self.config = config
        self.seed = int(seed)
        self.heuristic = HeuristicPolicy(config)
        A = config.act_dim
        std = [0.05, 0.05, 3.0] + ([20.0] if config.altitude_control else [])
        bound = [0.3, 0.3, 20.0] + ([config.alt_max_m - config.alt_min_m] if config.altitude_control else [])
        self.std0 = torch.tensor(std[:A]) * s.spread
        self.bound = torch.tensor(bound[:A])
        self.gen = torch.Generator().manual_seed(self.seed)
        self.sim = None
        self.mean: torch.Tensor | None = None
        self.calls = 0
        self.simulated_steps = 0

    def _planning_env(self, env):
        """The batched env of the clones, (k, w, f) in that order; built on first use."""
        from tirelay.env import RelayEnv

        if not isinstance(env, RelayEnv):
            raise TypeError(f"the planner branches RelayEnv worlds (RelayEnv.copy_worlds), got a {type(env).__name__}")
        s, W = self.settings, env.num_worlds
        if self.sim is None or self.sim.num_worlds != s.candidates * W * s.futures:
            self.sim = RelayEnv(self.config, s.candidates * W * s.futures, seed=[0] * s.candidates, arch=env.arch)
            self.src = torch.arange(W).repeat_interleave(s.futures).repeat(s.candidates)
            self.dst = torch.arange(self.sim.num_worlds)
            self.mean = torch.zeros(W, self.config.n_uavs, self.config.act_dim)
        return self.sim

    def _scores(self, env, shifts: torch.Tensor) -> torch.Tensor:
        """(K, W) mean return over the futures of H steps of each candidate shift (K, W, N, A)."""
        s = self.settings
        K, W = shifts.shape[:2]
        sim = self.sim
        sim.copy_worlds(self.src, self.dst, from_env=env)  # the clones keep the identities __call__ drew
        shift = shifts[:, :, None].expand(K, W, s.futures, *shifts.shape[2:]).reshape(sim.num_worlds, *shifts.shape[2:])
        ret = torch.zeros(sim.num_worlds)
        live = torch.ones(sim.num_worlds)
        for _ in range(s.horizon):
            res = sim.step(self.heuristic(sim, shift=shift))
            ret += res.reward * live
            live = live * (~res.info["done"]).float()
        self.simulated_steps += s.horizon * sim.num_worlds
        return ret.view(K, W, s.futures).mean(2)

    def __call__(self, env) -> torch.Tensor:
        s = self.settings
        sim = self._planning_env(env)
        # this step's futures, the same for every candidate of a world: one seed in each k block (the
        # iterations below score on these identities; each copy keeps them)
        sim.reset(seed=[int(mix32((self.seed * 1_000_003 + self.calls) & 0xFFFFFFFF)[0])] * s.candidates)
        W, N, A = env.num_worlds, self.config.n_uavs, self.config.act_dim
        new_episode = env.t.detach().cpu() == 0
        mean = torch.where(new_episode[:, None, None], torch.zeros_like(self.mean), self.mean)
        std = self.std0.expand(W, N, A).clone()
        n_elite = max(1, math.ceil(s.elite * s.candidates))
        best_score = torch.full((W,), -math.inf)
        best = mean.clone()
        for _ in range(s.iterations):
            noise = torch.randn((s.candidates, W, N, A), generator=self.gen)
            shifts = torch.maximum(torch.minimum(mean + std * noise, self.bound), -self.bound)
            shifts[0] = mean
            shifts[1] = 0.0
            score = self._scores(env, shifts)  # (K, W)
            top = score.topk(n_elite, dim=0).indices  # (E, W)
            elite = shifts.gather(0, top[..., None, None].expand(n_elite, W, N, A))
            mean = elite.mean(0)
            std = torch.maximum(elite.std(0, unbiased=False), 0.1 * self.std0) if n_elite > 1 else std
            top_score, k_best = score.max(0)
            better = top_score > best_score
            best = torch.where(better[:, None, None], shifts[k_best, torch.arange(W)], best)
            best_score = torch.maximum(best_score, top_score)
        self.mean = best
        self.calls += 1
        return self.heuristic(env, shift=best)
