"""What `tirelay bench env` measures (its command: tirelay/cli/world.py): world-steps/s of
the full env step, and with --profile the step's cost by phase."""

from __future__ import annotations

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
    u = torch.rand((worlds, config.n_uavs, config.act_dim), generator=gen)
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
