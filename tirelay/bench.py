"""`tirelay bench env`: world-steps/s of the full env step, Taichi against the NumPy reference;
with --profile, the step's cost by phase."""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import torch

from tirelay.config import RelayConfig


def machine_description() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "taichi_threads": int(os.environ.get("TIRELAY_THREADS", os.cpu_count() or 1)),
            "python": platform.python_version(), "torch": torch.__version__}


def fixed_actions(config: RelayConfig, worlds: int, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    u = torch.rand((worlds, config.n_uavs, 3), generator=gen)
    low, high = torch.tensor(config.action_low), torch.tensor(config.action_high)
    return low + u * (high - low)


def measure(env, actions: torch.Tensor, seconds: float, min_steps: int = 3) -> tuple[float, int]:
    """World-steps/s over at least `seconds` (after one warm-up step)."""
    env.step(actions)
    steps, start = 0, time.perf_counter()
    while True:
        env.step(actions)
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and steps >= min_steps:
            return env.num_worlds * steps / elapsed, steps


def cmd_bench_env(args: argparse.Namespace, config: RelayConfig) -> int:
    from tirelay.cli.options import write_json
    from tirelay.tables import format_table
    from tirelay.env import RelayEnv
    from tirelay.reference import ReferenceEnv

    machine = machine_description()
    rows, results = [], []
    for W in args.worlds:
        if W < 1:
            raise ValueError(f"--worlds must be >= 1, got {W}")
        actions = fixed_actions(config, W)
        fast_sps, steps = measure(RelayEnv(config, W, seed=0), actions, args.seconds)
        ref_sps = None
        if W <= args.reference_max_worlds:
            ref_sps, _ = measure(ReferenceEnv(config, W, seed=0), actions, min(args.seconds, 2.0), min_steps=1)
        results.append({"worlds": W, "taichi_world_steps_per_s": fast_sps, "taichi_steps_per_s": fast_sps / W,
                        "reference_world_steps_per_s": ref_sps, "measured_steps": steps})
        rows.append([str(W), f"{fast_sps:,.0f}", f"{fast_sps / W:,.1f}",
                     f"{ref_sps:,.0f}" if ref_sps else "-", f"{fast_sps / ref_sps:,.0f}x" if ref_sps else "-"])
        print(f"  W={W}: {fast_sps:,.0f} world-steps/s", flush=True)
    print()
    print(f"full step (dynamics, links, reward, observations, state, autoreset), "
          f"{config.n_uavs} UAVs, {config.n_ground} GPs, {config.n_nfz} NFZs, fixed random actions")
    print(f"machine: {machine['cpu']}, {machine['cores']} cores, Taichi threads {machine['taichi_threads']}")
    print(format_table(["worlds", "Taichi world-steps/s", "Taichi steps/s", "NumPy ref world-steps/s", "speed-up"], rows))
    write_json(args.json, {"machine": machine, "config": config.to_dict(), "results": results})
    return 0


# Phases in step order (kernels/world.py), each timed as what it adds to the step compiled
# with the phases before it; "launch and bookkeeping" is the step with none of them (the
# kernel launch, the loop over worlds, the reward sum, termination, outputs and totals).
PROFILE_PHASES = (("move, power, energy, zone test", "PH_MOVE"), ("GP motion", "PH_GPS"),
                  ("air-ground links, coverage", "PH_AIR_GROUND"), ("air-air links", "PH_AIR_AIR"),
                  ("relay connectivity", "PH_CONNECTIVITY"), ("explore grid", "PH_REWARD"),
                  ("observations and state", "PH_OBS"))


def profile_step(config: RelayConfig, worlds: int, seconds: float, rounds: int = 10) -> list[dict]:
    """[{phase, us_per_step, ns_per_world_step, share}] of one step of `worlds` worlds.

    Each cumulative variant's cost is the fastest of its single steps, timed in `rounds`
    interleaved rounds (on a shared machine a step's time varies 2-3x; the fastest is the
    stable figure). The autoreset row is a reset of every world (what the step does for a
    world whose episode ended) divided by max_steps: its cost per step when episodes run
    to their end."""
    from tirelay.env import RelayEnv
    from tirelay.kernels import world as K

    masks, mask = [0], 0
    for _, name in PROFILE_PHASES:
        mask |= getattr(K, name)
        masks.append(mask)
    actions = fixed_actions(config, worlds)
    envs = [RelayEnv(config, worlds, seed=0) for _ in masks]
    for env, m in zip(envs, masks):
        env.profile_step(actions, m)  # compile (cached) and warm up
    best = [math.inf] * (len(masks) + 1)
    budget = seconds / rounds / (len(masks) + 1)
    for _ in range(rounds):
        for k, (env, m) in enumerate(zip(envs, masks)):
            t_end = time.perf_counter() + budget
            while time.perf_counter() < t_end:
                t0 = time.perf_counter()
                env.profile_step(actions, m)
                best[k] = min(best[k], time.perf_counter() - t0)
        t_end = time.perf_counter() + budget
        while time.perf_counter() < t_end:
            t0 = time.perf_counter()
            envs[-1].reset()
            best[-1] = min(best[-1], time.perf_counter() - t0)
    names = ["launch and bookkeeping"] + [label for label, _ in PROFILE_PHASES] + ["autoreset (per step)"]
    costs = [best[0]] + [best[k] - best[k - 1] for k in range(1, len(masks))] + [best[-1] / config.max_steps]
    total = sum(costs)
    return [{"phase": n, "us_per_step": 1e6 * c, "ns_per_world_step": 1e9 * c / worlds, "share": c / total}
            for n, c in zip(names, costs)]


def cmd_bench_profile(args: argparse.Namespace, config: RelayConfig) -> int:
    from tirelay.cli.options import write_json
    from tirelay.tables import format_table

    machine = machine_description()
    out = {}
    for W in args.worlds:
        rows = profile_step(config, W, args.seconds)
        out[str(W)] = rows
        total = sum(r["us_per_step"] for r in rows)
        print(f"\n{W} world(s): {total:,.1f} us per step = {1e6 * W / total:,.0f} world-steps/s")
        print(format_table(["phase", "us/step", "ns/world-step", "share"],
                           [[r["phase"], f"{r['us_per_step']:,.1f}", f"{r['ns_per_world_step']:,.1f}",
                             f"{100 * r['share']:.0f}%"] for r in rows]))
    print(f"\nmachine: {machine['cpu']}, {machine['cores']} cores, Taichi threads {machine['taichi_threads']}; "
          "a phase's cost is what it adds to the step compiled with the phases above it (fastest single "
          "step over 10 interleaved rounds); autoreset is a full reset / max_steps; small negatives are noise")
    write_json(args.json, {"machine": machine, "config": config.to_dict(), "profile": out})
    return 0
