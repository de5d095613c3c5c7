"""`tirelay bench train`: end-to-end training throughput, split into simulator, rollout policy and update."""

from __future__ import annotations

import time

import torch

from tirelay.config import RelayConfig
from tirelay.train.config import OFFPOLICY_ALGOS, TrainConfig
from tirelay.train.config import PRESETS as TRAIN_PRESETS
from tirelay.train.runner import thread_plan

PRESETS = {
    # `tirelay train --preset NAME`: default (2x64 tanh MLPs, 5 epochs, T=32 x 256 worlds), strong, invariant;
    # the kickstart of strong is a one-off before training and is not part of an iteration
    **{k: {f: v for f, v in p.items() if not f.startswith("pretrain")} for k, p in TRAIN_PRESETS.items()},
    # BenchMARL's MAPPO on VMAS-like settings: 2x256 tanh actor and critic (shared parameters),
    # 600 worlds x 100 steps = 60k frames per iteration, 45 epochs of 15 minibatches of 4000
    # frames (BenchMARL: 4096).
    "benchmarl": {"hidden": 256, "layers": 2, "activation": "tanh", "worlds": 600, "rollout_steps": 100,
                  "epochs": 45, "minibatches": 15, "share_policy": True},
}


def bench_train(env_cfg: RelayConfig, algo: str, seeds: int, preset: str, iterations: int = 1,
                seconds: float = 10.0, warmup: int = 1, extra: dict | None = None, roofline: bool = True) -> dict:
    """World-steps/s of full iterations (after `warmup`): at least `iterations` and at least
    `seconds` of them, with the time split between env.step, rollout policy and update, and
    (`roofline`) the update's FLOPs against the batched-GEMM roofline (train/efficiency.py)."""
    from tirelay.train.algos import make_learner

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    # off-policy: no random-action warm-up, so every timed step includes its gradient updates
    no_warmup = {"warmup_steps": 0} if algo in OFFPOLICY_ALGOS else {}
    fields = {"seeds": seeds, **no_warmup, **PRESETS[preset], "algo": algo, **(extra or {})}
    tc = TrainConfig.from_dict(fields)
    _, lanes = thread_plan(tc)  # process-wide; 1 is far faster on a machine shared with other jobs
    learner = make_learner(env_cfg, tc, lanes=lanes)
    try:
        for _ in range(warmup):
            learner.iterate()
        before = dict(learner.timings)
        # CPU time of this process and its lane processes: less sensitive to other jobs than wall time
        cpu0 = time.process_time() + learner.worker_cpu_seconds()
        t0 = time.perf_counter()
        per_iteration: list[float] = []
        while len(per_iteration) < iterations or time.perf_counter() - t0 < seconds:
            t1 = time.perf_counter()
            learner.iterate()
            per_iteration.append(time.perf_counter() - t1)
        wall = time.perf_counter() - t0
        cpu = time.process_time() + learner.worker_cpu_seconds() - cpu0
        median = sorted(per_iteration)[len(per_iteration) // 2]
        split = {k: learner.timings[k] - before[k] for k in before}
        iterations = len(per_iteration)
        effi = None
        if roofline and algo not in OFFPOLICY_ALGOS:  # the account is of a rollout and a PPO update
            from tirelay.train.efficiency import efficiency

            effi = efficiency(learner, split["update"] / iterations, split["policy"] / iterations)
    finally:
        learner.close()
    steps = iterations * tc.iteration_steps * seeds
    return {"algo": algo, "preset": preset, "seeds": seeds, "worlds_per_replica": tc.worlds,
            "rollout_steps": tc.rollout_steps, "epochs": tc.epochs, "minibatches": tc.minibatches,
            "hidden": tc.hidden, "share_policy": tc.share_policy, "iterations": iterations,
            "batch_size": tc.batch_size, "updates_per_step": tc.updates_per_step,
            "torch_threads": torch.get_num_threads(), "update_lanes": getattr(learner, "lanes", 1),
            "lane_processes": getattr(learner, "processes", False),
            "lane_split": "members" if getattr(learner, "member_ranges", None) else "rows",
            "world_steps": steps, "wall_s": wall, "cpu_s": cpu, "world_steps_per_s": steps / wall,
            "world_steps_per_cpu_s": steps / cpu,
            "per_replica_world_steps_per_s": steps / wall / seeds,
            "median_iteration_world_steps_per_s": tc.iteration_steps * seeds / median,
            "seconds": split, "share": {k: v / wall for k, v in split.items()}, "efficiency": effi}


def format_bench(results: list[dict]) -> str:
    from tirelay.tables import format_table

    rows = []
    for r in results:
        share = r["share"]
        rows.append([r["preset"], r["algo"], r["seeds"], r["seeds"] * r["worlds_per_replica"],
                     f"{r['world_steps_per_s']:,.0f}", f"{r['median_iteration_world_steps_per_s']:,.0f}",
                     f"{r['per_replica_world_steps_per_s']:,.0f}", f"{r['world_steps_per_cpu_s']:,.0f}",
                     f"{100 * share['env']:.1f}%",
                     f"{100 * share['policy']:.1f}%", f"{100 * share['update']:.1f}%"])
    header = ["preset", "algo", "seeds", "worlds", "world-steps/s", "(median iteration)", "per replica",
              "per CPU-second", "env.step", "rollout policy", "update"]
    lines = [format_table(header, rows)]
    for r in results:
        e = r.get("efficiency")
        if not e:
            if r["algo"] in OFFPOLICY_ALGOS:
                lines.append(f"seeds={r['seeds']}: no FLOP and roofline account for {r['algo']} (MAPPO and "
                             "Mix-Greedy MAPPO only: a rollout and a PPO update)")
            continue
        lanes = r.get("update_lanes", 1)
        kind = "processes" if r.get("lane_processes") else "lanes"
        split = f", split by {r.get('lane_split', 'rows')}" if lanes > 1 else ""
        how = f"in {lanes} {kind} (one torch thread each{split}) " if lanes > 1 else ""
        line = (f"seeds={r['seeds']}: update {how}{e['update_gflop']:.2f} GFLOP per iteration at "
                f"{e['update_gflops_achieved']:.1f} GFLOP/s, rollout policy {e['rollout_gflop']:.2f} GFLOP at "
                f"{e['rollout_policy_gflops_achieved']:.1f} GFLOP/s")
        if "roofline_gflops_1_thread" in e:
            line += (f"; batched-GEMM roofline at its layer sizes {e['roofline_gflops_1_thread']:.1f} GFLOP/s on 1 "
                     f"thread, {e['roofline_gflops_2_threads']:.1f} on 2: the update runs at "
                     f"{100 * e['roofline_fraction_1']:.0f}% / {100 * e['roofline_fraction_2']:.0f}% of them")
        lines.append(line)
    return "\n".join(lines)
