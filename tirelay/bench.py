"""`tirelay bench env`: world-steps/s of the full env step, Taichi against the NumPy reference."""

from __future__ import annotations

import argparse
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
