"""How far the learner is from the machine's limit: FLOPs of an iteration against the batched-
GEMM roofline at the layer sizes it uses (`tirelay bench train`).

FLOPs are counted by torch (`torch.utils.flop_counter.FlopCounterMode`: matmuls, forward and
backward) over one rollout and one update. The roofline is this machine's measured speed of
`torch.baddbmm` at each layer's shape, (members, minibatch rows, in, out), on 1 and 2 threads:
an update whose every matmul ran at that speed, and nothing else took time, would take
`ideal_s`; the fraction is ideal_s / the update's measured time.
"""

from __future__ import annotations

import time

import torch


def count_flops(fn) -> int:
    """Matmul FLOPs (forward and backward) torch counts while `fn()` runs."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def update_flops(learner) -> int:
    """Matmul FLOPs of one update of `learner` (it runs one). The counter sees only its own
    thread's ops, so MAPPO's lanes (the same matmuls, split over threads or processes by rows or
    by members) run as one meanwhile."""
    lanes, member_lane = getattr(learner, "lanes", 1), getattr(learner, "_member_lane", None)
    if lanes > 1:
        learner.lanes, learner._member_lane = 1, None
    try:
        return count_flops(learner.update)
    finally:
        if lanes > 1:
            learner.lanes, learner._member_lane = lanes, member_lane


def layer_shapes(learner) -> list[tuple[int, int, int, int]]:
    """(members P, rows per member per minibatch B, in, out) of every layer the PPO update
    runs, for MLP actors and critics (MAPPO); [] where the networks are not PopMLPs."""
    tc = learner.tc
    shapes = []
    for net, rows in ((learner.actor, tc.rollout_steps * tc.worlds * (learner.N if learner.actor.shared else 1)),
                      (learner.critic, tc.rollout_steps * tc.worlds)):
        mlp = getattr(net, "mlp", None)
        if mlp is None or not hasattr(mlp, "weights"):
            return []
        for w in mlp.weights:
            P, i, o = w.shape
            shapes.append((int(P), max(1, rows // tc.minibatches), int(i), int(o)))
    return shapes


def gemm_rate(P: int, B: int, i: int, o: int, threads: int, seconds: float = 0.2) -> float:
    """GFLOP/s of torch.baddbmm (P, B, i) x (P, i, o) + bias on `threads` threads (best of 3)."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        x, w, b = torch.randn(P, B, i), torch.randn(P, i, o), torch.randn(P, 1, o)
        out = torch.empty(P, B, o)
        torch.baddbmm(b, x, w, out=out)
        flops = 2.0 * P * B * i * o
        best = 0.0
        for _ in range(3):
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds / 3:
                torch.baddbmm(b, x, w, out=out)
                n += 1
            best = max(best, n * flops / (time.perf_counter() - t0))
        return best / 1e9
    finally:
        torch.set_num_threads(before)


def efficiency(learner, update_s: float, policy_s: float) -> dict:
    """FLOPs of one rollout and one update of `learner` (it runs them), the achieved GFLOP/s
    given the measured seconds per iteration, and the roofline on 1 and 2 threads."""
    # with lane processes this process steps only its share of the worlds, the same matmuls per world
    rollout = count_flops(learner.collect) / getattr(learner, "own_world_share", 1.0)
    update = update_flops(learner)
    out = {"rollout_gflop": rollout / 1e9, "update_gflop": update / 1e9,
           "update_gflops_achieved": update / 1e9 / update_s if update_s > 0 else float("nan"),
           "rollout_policy_gflops_achieved": rollout / 1e9 / policy_s if policy_s > 0 else float("nan")}
    shapes = layer_shapes(learner)
    if shapes:
        weights = [2.0 * P * B * i * o for P, B, i, o in shapes]  # each layer's share of the matmul work
        total = sum(weights)
        for threads in (1, 2):
            rates = [gemm_rate(*s, threads=threads) for s in shapes]
            roofline = total / sum(wt / r for wt, r in zip(weights, rates))  # FLOP-weighted harmonic mean
            out[f"roofline_gflops_{threads}_thread{'s' if threads > 1 else ''}"] = roofline
            out[f"ideal_update_s_{threads}"] = update / 1e9 / roofline
            out[f"roofline_fraction_{threads}"] = out["update_gflops_achieved"] / roofline
        out["layer_shapes"] = [list(s) for s in shapes]
    return out
