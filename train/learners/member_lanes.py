"""MAPPO's lane processes split by member (`TrainConfig.lane_split = "members"`, the default).

A member is one actor or one critic of the population (actor p: (S x N) or S of them; critic: S).
Every term of the update keeps to its member: the loss is a sum of per-member means, the gradient
clip is per member, Adam is elementwise. So lane k can own a contiguous range of the actors and of
the critics, and run every epoch and minibatch on them alone, on all of each minibatch's rows:
its networks are views of its members' slices of the parameters (`member_view`), it clips and
steps them itself (`MemberLane`), and the lanes meet once per update instead of once per minibatch
(no parts to sum, nothing done by one lane while the other waits). Every per-member number is the
one the whole population computes on one thread, bit for bit (tests/test_train_member_lanes.py).

Where the members do not split evenly (`member_split`: the lanes' shares of the matmul work more
than 15% apart, e.g. one shared actor and one critic), where a network is not a PopMLP actor or
critic, with several critics per replica, or with fewer than 16 rows a member in a minibatch, the
lanes split rows instead (mappo.py).
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from tirelay.train.learners.optim import ADAM_BETAS, adam_foreach_
from tirelay.train.learners.ppo_data import Batch
from tirelay.train.networks.nets import Actor, Critic

MAX_IMBALANCE = 1.15  # the largest lane's matmul work over the mean's, beyond which lanes split rows
# fewest rows a member in a minibatch: torch's CPU matmul (MKL) may round a product of a few rows
# differently with fewer matrices in the batch (seen at 7 and 9 rows, never at 16 or more)
MIN_ROWS = 16


def member_split(learner, lanes: int) -> list[tuple[tuple[int, int], tuple[int, int]]] | None:
    """Each lane's (actor members, critic members) as (lo, hi) ranges, actors and critics laid end to
    end and cut where the matmul work (rows x FLOPs a row) is closest to even; None where it cannot be
    even enough (MAX_IMBALANCE) or the networks are not PopMLP actors and critics of one critic per replica."""
    actor, critic = learner.actor, learner.critic
    if type(actor) is not Actor or type(critic) is not Critic or critic.per_agent != 1 or lanes < 2:
        return None
    rows_a = learner.ro.obs[..., 0].numel() // actor.pop  # a member's rows in the batch
    rows_c = learner.T * learner.Wr
    if min(rows_a, rows_c) // learner.tc.minibatches < MIN_ROWS:
        return None
    per_row = [sum(w[0].numel() for w in net.mlp.weights) for net in (actor, critic)]
    costs = [rows_a * per_row[0]] * actor.pop + [rows_c * per_row[1]] * critic.pop
    total = sum(costs)
    cuts, acc = [0], 0.0
    for k, c in enumerate(costs[:-1]):  # cut after unit k when the next unit would take the lane past its share
        acc += c
        target = total * len(cuts) / lanes
        if len(cuts) < lanes and abs(acc - target) <= abs(acc + costs[k + 1] - target):
            cuts.append(k + 1)
    cuts.append(len(costs))
    if len(cuts) != lanes + 1 or len(set(cuts)) != len(cuts):
        return None
    shares = [sum(costs[a:b]) for a, b in zip(cuts, cuts[1:])]
    if max(shares) > MAX_IMBALANCE * total / lanes:
        return None
    Pa = actor.pop
    return [((min(a, Pa), min(b, Pa)), (max(a, Pa) - Pa, max(b, Pa) - Pa)) for a, b in zip(cuts, cuts[1:])]


def lane_slices(learner, actors: tuple[int, int], critics: tuple[int, int], tensors: list) -> list:
    """These members' slices of per-parameter tensors (in `learner._params` order: the actor's, then
    the critic's; tensors or tuples of them), the parameters with none of these members left out."""
    n_actor = len(list(learner.actor.parameters()))
    out = []
    for i, t in enumerate(tensors):
        lo, hi = actors if i < n_actor else critics
        if hi > lo:
            out.append(tuple(x[lo:hi] for x in t) if isinstance(t, tuple) else t[lo:hi])
    return out


def member_view(net: Actor | Critic, lo: int, hi: int) -> Actor | Critic | None:
    """`net` restricted to members lo..hi-1: its parameters are views of theirs (an in-place step of
    one is a step of the other); None for an empty range."""
    if hi <= lo:
        return None
    sub = copy.deepcopy(net)
    for p_sub, p in zip(sub.parameters(), net.parameters()):
        p_sub.data = p.data[lo:hi]
    sub.pop = sub.mlp.pop = hi - lo
    return sub


def member_batch(b: Batch, actors: tuple[int, int], critics: tuple[int, int]) -> Batch:
    """The training batch's rows of these members (views)."""
    a0, a1 = actors
    c0, c1 = critics
    return b._replace(obs=b.obs[a0:a1], act=b.act[a0:a1], logp=b.logp[a0:a1], adv=b.adv[a0:a1], mask=b.mask[a0:a1],
                      weight=None if b.weight is None else b.weight[a0:a1], state=b.state[c0:c1],
                      ret=b.ret[c0:c1], v_old=b.v_old[c0:c1])


class MemberLane:
    """One lane's members: their networks, and Adam on their slices of the parameters with the
    moments in `moments` (exp_avg and exp_avg_sq per parameter, in the order of `params`).

    The clip and the step are FlatAdam's (optim.py) on these slices, op for op: the same bits."""

    def __init__(self, learner, actors: tuple[int, int], critics: tuple[int, int],
                 moments: list[tuple[torch.Tensor, torch.Tensor]]) -> None:
        self.learner, self.actors, self.critics = learner, actors, critics
        self.actor = member_view(learner.actor, *actors)
        self.critic = member_view(learner.critic, *critics)
        self.groups = [list(net.parameters()) if net is not None else [] for net in (self.actor, self.critic)]
        self.params = self.groups[0] + self.groups[1]
        self.moments = moments
        self.steps = np.float32(0.0)  # Adam's count, a float32 as FlatAdam keeps it (no tensor to read back)

    def update(self, b: Batch, perms: list[tuple[torch.Tensor, torch.Tensor]], lrs: tuple[float, float],
               steps: float) -> dict[str, torch.Tensor]:
        """Every epoch's minibatches (perms: per epoch (critic, actor) shuffles of every member) on this
        lane's members from Adam count `steps`; the per-member sums over minibatches of the diagnostics."""
        L, tc = self.learner, self.learner.tc
        (a0, a1), (c0, c1) = self.actors, self.critics
        mine = member_batch(b, self.actors, self.critics)
        self.steps = np.float32(steps)
        sums: dict[str, torch.Tensor] = {}
        for perm_c, perm_a in perms:
            mbs_a = [mb[a0:a1] for mb in torch.tensor_split(perm_a, tc.minibatches, dim=1)]
            # the alive samples of its actors (whole numbers: the same bits as counted for all)
            counts = L._alive_counts(mine, mbs_a) if self.actor is not None else [None] * len(mbs_a)
            for mb_c, mb_a, cnt in zip(torch.tensor_split(perm_c, tc.minibatches, dim=1), mbs_a, counts):
                loss, diag = L._loss(mine, mb_a, mb_c[c0:c1], cnt, mb_c.shape[1], True,
                                     actor=self.actor, critic=self.critic)
                grads = list(torch.autograd.grad(loss, self.params))
                norms = self._clip(grads, tc.max_grad_norm)
                if self.actor is not None:
                    diag["actor_grad_norm"] = norms[0]
                if self.critic is not None:
                    diag["critic_grad_norm"] = norms[1]
                self._step(grads, lrs)
                for k, v in diag.items():
                    sums[k] = sums[k] + v if k in sums else v.clone()
        return sums

    def _clip(self, grads: list[torch.Tensor], max_norm: float) -> list[torch.Tensor | None]:
        """FlatAdam.clip_group per group on these gradients: (members,) norms before clipping."""
        norms, k = [], 0
        with torch.no_grad():
            for group, (lo, hi), net in zip(self.groups, (self.actors, self.critics),
                                            (self.learner.actor, self.learner.critic)):
                gs = grads[k:k + len(group)]
                k += len(group)
                if not gs:
                    norms.append(None)
                    continue
                # the parameters' sums laid out for the whole population, as FlatAdam sums them: how torch
                # adds up a column of a (parameters, members) tensor depends on the number of members
                sums = torch.zeros(len(gs), net.pop)
                sums[:, lo:hi] = torch.stack([g.pow(2).reshape(hi - lo, -1).sum(1) for g in gs])
                norm = sums.sum(0)[lo:hi].sqrt()
                scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
                torch._foreach_mul_(gs, [scale.view(-1, *([1] * (g.dim() - 1))) for g in gs])
                norms.append(norm)
        return norms

    def _step(self, grads: list[torch.Tensor], lrs: tuple[float, float]) -> None:
        """FlatAdam's step on each of these parameters (optim.adam_foreach_)."""
        self.steps = self.steps + np.float32(1.0)  # float32 arithmetic, as FlatAdam's steps.add_(1.0)
        groups = [([p.data for p in group], lr) for group, lr in zip(self.groups, lrs) if group]
        with torch.no_grad():
            adam_foreach_(groups, grads, [m for m, _ in self.moments], [v for _, v in self.moments],
                          float(self.steps), ADAM_BETAS, self.learner.tc.adam_eps)
