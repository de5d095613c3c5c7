"""`tirelay bench train`: end-to-end training throughput, split into simulator, rollout policy and update."""

from __future__ import annotations

import time

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig

PRESETS = {
    # the defaults of TrainConfig: 2x64 tanh MLPs, 5 epochs, T=32 x 1024 worlds per replica
    "default": {},
    # BenchMARL's MAPPO on VMAS-like settings: 2x256 tanh actor and critic (shared parameters),
    # 600 worlds x 100 steps = 60k frames per iteration, 45 epochs of 15 minibatches of 4000
    # frames (BenchMARL: 4096).
    "benchmarl": {"hidden": 256, "layers": 2, "activation": "tanh", "worlds": 600, "rollout_steps": 100,
                  "epochs": 45, "minibatches": 15, "share_policy": True},
}


def bench_train(env_cfg: RelayConfig, algo: str, seeds: int, preset: str, iterations: int,
                warmup: int = 1, extra: dict | None = None) -> dict:
    """World-steps/s of `iterations` full iterations (after `warmup`), with the time split."""
    from tirelay.train.learner import Learner

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    fields = {"algo": algo, "seeds": seeds, **PRESETS[preset], **(extra or {})}
    tc = TrainConfig.from_dict(fields)
    learner = Learner(env_cfg, tc)
    for _ in range(warmup):
        learner.iterate()
    before = dict(learner.timings)
    t0 = time.perf_counter()
    for _ in range(iterations):
        learner.iterate()
    wall = time.perf_counter() - t0
    split = {k: learner.timings[k] - before[k] for k in before}
    steps = iterations * tc.iteration_steps * seeds
    return {"algo": algo, "preset": preset, "seeds": seeds, "worlds_per_replica": tc.worlds,
            "rollout_steps": tc.rollout_steps, "epochs": tc.epochs, "minibatches": tc.minibatches,
            "hidden": tc.hidden, "share_policy": tc.share_policy, "iterations": iterations,
            "world_steps": steps, "wall_s": wall, "world_steps_per_s": steps / wall,
            "per_replica_world_steps_per_s": steps / wall / seeds,
            "seconds": split, "share": {k: v / wall for k, v in split.items()}}


def format_bench(results: list[dict]) -> str:
    from tirelay.commands import format_table

    rows = [[r["preset"], r["algo"], r["seeds"], r["seeds"] * r["worlds_per_replica"], f"{r['world_steps_per_s']:,.0f}",
             f"{r['per_replica_world_steps_per_s']:,.0f}", f"{100 * r['share']['env']:.1f}%",
             f"{100 * r['share']['policy']:.1f}%", f"{100 * r['share']['update']:.1f}%"] for r in results]
    return format_table(["preset", "algo", "seeds", "worlds", "world-steps/s", "per replica", "env.step",
                         "rollout policy", "update"], rows)
