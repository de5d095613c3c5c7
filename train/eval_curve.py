"""Evaluation while training: every `eval_every` iterations, each replica's deterministic policy plays
the first episode of the same fixed, fresh worlds (never the training worlds, never `tirelay eval`'s),
so `eval_return` in metrics.csv is a learning curve without exploration noise.

It reads the learner's actors and touches none of its generators, so training is the same with or
without it, bit for bit.
"""

from __future__ import annotations

import torch

from tirelay.train.networks.actions import ActionMap

CURVE_SEED = 2_000_003  # training uses seed .. seed + S - 1, `tirelay eval` 1_000_003 and up
CURVE_COLUMNS = ("eval_return", "eval_coverage", "eval_connectivity")


class EvalCurve:
    """`curve(learner)` -> {column: (S,) tensor} over `worlds` evaluation worlds per replica."""

    def __init__(self, worlds: int) -> None:
        self.worlds = worlds

    @torch.no_grad()
    def __call__(self, learner) -> dict[str, torch.Tensor]:
        from tirelay.env import RelayEnv

        cfg, S, N, We = learner.env_config, learner.tc.seeds, learner.env_config.n_uavs, self.worlds
        A = cfg.act_dim
        env = RelayEnv(cfg, S * We, seed=[CURVE_SEED] * S)  # replica s's block: the same worlds for all
        actor = learner.actor
        to_env = ActionMap.of_actor(actor, cfg)
        act = torch.zeros(S * We, N, A)
        finished = torch.zeros(S * We, dtype=torch.bool)
        sums = {k: torch.zeros(S * We) for k in CURVE_COLUMNS}
        keys = {"eval_return": "episode_return", "eval_coverage": "episode_coverage",
                "eval_connectivity": "episode_connectivity"}
        for _ in range(cfg.max_steps):
            obs = env.obs.view(S, We, N, -1).transpose(1, 2).reshape(actor.pop, -1, env.obs_dim)
            a = actor.mean(obs).view(S, N, We, A).transpose(1, 2).reshape(S * We, N, A)
            act.copy_(to_env(a, env.obs, env))
            info = env.step(act).info
            first = info["done"] & ~finished
            for col, key in keys.items():
                sums[col] = torch.where(first, info[key].float(), sums[col])
            finished |= info["done"]
            if bool(finished.all()):
                break
        return {k: v.view(S, We).mean(1) for k, v in sums.items()}
