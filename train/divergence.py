"""A learner whose numbers stopped being numbers: found once per iteration, stopped in one line.

After each iteration the trainer calls `check_finite(learner, metrics)`: first the iteration's
losses and gradient norms (sums over its minibatches or gradient updates, so a NaN or inf in any
of them shows; the trainer reads them back for metrics.csv anyway), then every parameter of every
network (one `isfinite` per tensor and one read back for all of them). Between the two, the env's
check of the actions (`check_actions`, tirelay.env.NonFiniteActions) catches a policy that
overflows: `actions_diverged` names its replica. `Diverged` says which quantity, iteration,
replica and seed; the trainer adds what it kept (its last checkpoint, written after a check
passed, so finite) and what to change.

Nothing here runs per minibatch or per env step, and importing this module imports no torch.
"""

from __future__ import annotations

import math

# the iteration's numbers that are sums over its minibatches / gradient updates (metrics.csv columns)
WATCHED = ("policy_loss", "value_loss", "actor_grad_norm", "critic_grad_norm")
# the learning rates each learner has (TrainConfig fields): what the advice lowers
LEARNING_RATES = {"mappo": ("lr", "critic_lr"), "mixgreedy": ("lr", "critic_lr"),
                  "masac": ("pi_lr", "q_lr", "alpha_lr"), "maddpg": ("pi_lr", "q_lr")}


class Diverged(ArithmeticError):
    """`quantity` (e.g. 'value_loss', 'critic parameters', 'actions') of replica `replica` (seed
    `seed`; None where it is not one replica's) became `value` (NaN or ±inf) at `iteration`.
    `kept`, `change` and `then` (what is intact, what to change, the command that goes on) are
    set by the trainer."""

    def __init__(self, quantity: str, value: float, iteration: int, replica: int | None, seed: int | None) -> None:
        super().__init__(quantity)
        self.quantity, self.value, self.iteration = quantity, value, iteration
        self.replica, self.seed = replica, seed
        self.kept = self.change = self.then = ""

    def __str__(self) -> str:
        where = "" if self.replica is None else f" in replica {self.replica} (seed {self.seed})"
        go_on = f"{self.change}, then {self.then}" if self.change and self.then else self.change or self.then
        parts = [f"training diverged at iteration {self.iteration}: {self.quantity} became {self.value}{where}",
                 self.kept, go_on]
        return "; ".join(p for p in parts if p)


def check_finite(learner, metrics: dict[str, list[float]]) -> None:
    """Raise `Diverged` if the iteration `learner` just finished left a non-finite loss, gradient
    norm (`metrics`: its per-replica numbers) or parameter."""
    import torch

    seeds = learner.tc.seed_list
    if learner.updated:  # an off-policy learner still in its warm-up has no losses (NaN) yet
        for name in WATCHED:
            for r, v in enumerate(metrics.get(name, ())):
                if not math.isfinite(v):
                    raise Diverged(name, v, learner.iteration, r, seeds[r])
    nets = learner.watched()
    flags = [torch.isfinite(p).all() for params in nets.values() for p in params]
    if not flags or bool(torch.stack(flags).all()):
        return
    for net, params in nets.items():  # found: which network, which replica (rare, so no hurry)
        for p in params:
            bad = ~torch.isfinite(p.detach())
            if bad.any():
                value = float(p.detach()[bad].flatten()[0])
                r = _replica_of(bad, learner.S)
                raise Diverged(f"{net} parameters", value, learner.iteration, r, None if r is None else seeds[r])


def _replica_of(bad, S: int) -> int | None:
    """The first replica with a non-finite entry in a parameter whose leading dim is its members
    (S x members per replica), or None when its layout is not that."""
    if bad.dim() == 0 or bad.shape[0] % S:
        return None
    member = int(bad.flatten(1).any(1).nonzero()[0, 0]) if bad.dim() > 1 else int(bad.nonzero()[0, 0])
    return member // (bad.shape[0] // S)


def actions_diverged(learner, error) -> Diverged:
    """The env refused the non-finite actions of its world `error.world` (tirelay.env.NonFiniteActions)
    in the rollout of the iteration after `learner.iteration`: that world's replica diverged."""
    r = error.world // (learner.env.num_worlds // learner.S)
    return Diverged(f"actions (world {error.world}, uav_{error.agent})", error.value, learner.iteration + 1, r,
                    learner.tc.seed_list[r])


def advice(tc) -> str:
    """What to change after a divergence: each learning rate a tenth, or a tighter gradient clip,
    as the flags `tirelay train --resume` takes."""
    rates = LEARNING_RATES[tc.algo]
    now = ", ".join(f"{k} {getattr(tc, k):g}" for k in rates)
    return (f"lower the learning rates (now {now}) or clip the gradients harder (max_grad_norm, now "
            f"{tc.max_grad_norm:g})")


def lower_rates_flags(tc) -> str:
    """'--lr 5 --critic-lr 5': a tenth of each learning rate, as flags."""
    return " ".join(f"--{k.replace('_', '-')} {getattr(tc, k) / 10:g}" for k in LEARNING_RATES[tc.algo])
