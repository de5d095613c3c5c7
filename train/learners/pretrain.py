"""Kickstarting MAPPO from a teacher: the built-in heuristic (`--pretrain heuristic`) or the
planner (`--pretrain planner`, tirelay.planner: the heuristic's plan improved by search on
branched worlds at every step).

Before the first PPO iteration, the teacher plays one episode in each of `pretrain_worlds`
fresh worlds per replica (seeds never used for training or evaluation). The actors' means
are regressed onto its actions (behaviour cloning, masked to live UAVs). Each further round
(`pretrain_rounds`, DAgger) plays the clone, labels the states it reaches with the
teacher's actions and refits on everything so far; the critic is fit to the discounted
returns of the last round's behaviour. So PPO starts in the heuristic's basin of the return
with a critic that already values it, instead of in the "cluster the UAVs" optimum that
MAPPO from scratch settles in (docs/strong-recipe.md). Everything after that is plain (Mix-Greedy) MAPPO on the
env's own reward; the heuristic is never consulted again.

The heuristic reads the world state, but every quantity it uses (own position, battery and
time; every GP and other UAV relative to self; the zones) is in each UAV's observation, so
a decentralised actor can represent it. The planner also simulates the future from the true
state; the actor learns what it can of that from its own observation. The planner's simulated
world-steps are not training interaction: `pretrain` reports them apart
(`teacher_simulated_steps`, in the run folder's pretrain.json).

Replica s's data, shuffles and losses are its own, so a population still trains each
replica exactly as a solo run with its seed.
"""

from __future__ import annotations

import torch

from tirelay import interrupts
from tirelay.env import RelayEnv
from tirelay.planner import PlannerPolicy
from tirelay.policies import HeuristicPolicy
from tirelay.train.learners.gae import gae
from tirelay.train.networks.nets import take

PRETRAIN_SEED = 3_000_017  # far from training seeds, `tirelay eval`'s 1_000_003 and the eval curve's
MINIBATCH = 4096  # rows per member per gradient step


def make_teacher(learner, round_: int):
    """The policy whose actions label the pretraining states (tc.pretrain)."""
    cfg, tc = learner.env_config, learner.tc
    if tc.pretrain == "planner":
        return PlannerPolicy(cfg, seed=PRETRAIN_SEED + round_, candidates=tc.teacher_candidates,
                             horizon=tc.teacher_horizon)
    return HeuristicPolicy(cfg)


@torch.no_grad()
def labelled_rollout(learner, round_: int, teacher) -> dict[str, torch.Tensor]:
    """One episode of every pretraining world with `teacher`'s action as the label at every step.
    Round 0 acts with the teacher; later rounds (DAgger) act with the actors' means, so the labels
    cover the states the cloned policy reaches. Agent data (S, N, T, W, ...), world data (S, T, W)."""
    cfg, tc = learner.env_config, learner.tc
    S, N, W, T = tc.seeds, cfg.n_uavs, tc.pretrain_worlds, cfg.max_steps
    env = RelayEnv(cfg, S * W, seed=[PRETRAIN_SEED + 7919 * round_ + s for s in tc.seed_list])
    actor, amap = learner.actor, learner.action_map
    D, Ds, A = env.obs_dim, env.state_dim, cfg.act_dim
    obs = torch.zeros(S, N, T, W, D)
    act = torch.zeros(S, N, T, W, A)
    alive = torch.zeros(S, N, T, W, dtype=torch.bool)
    state = torch.zeros(S, T, W, Ds)
    reward = torch.zeros(S, T, W)
    done = torch.zeros(S, T, W, dtype=torch.bool)
    for t in range(T):
        interrupts.raise_if_requested()  # Ctrl-C: abandon pretraining (the run has no checkpoint yet)
        o = obs[:, :, t]
        o.copy_(env.obs.view(S, W, N, D).transpose(1, 2))
        alive[:, :, t] = env.alive.view(S, W, N).transpose(1, 2)
        state[:, t] = env.state.view(S, W, Ds)
        a = teacher(env)
        act[:, :, t] = ((a - amap.low) / amap.span * 2.0 - 1.0).clamp(-1.0, 1.0).view(S, W, N, A).transpose(1, 2)
        if round_ > 0:
            u = actor.mean(o.reshape(actor.pop, -1, D)).view(S, N, W, A).clamp(-1.0, 1.0)
            a = amap(u.transpose(1, 2).reshape(S * W, N, A), env.obs.view(S * W, N, D), env)  # orbit, shield
        res = env.step(a)
        reward[:, t] = res.reward.view(S, W)
        done[:, t] = res.info["done"].view(S, W)
    return {"obs": obs, "act": act, "alive": alive, "state": state, "reward": reward, "done": done}


def pretrain(learner) -> dict[str, float]:
    """Behaviour-clone the teacher (tc.pretrain) into `learner`'s actors (plus pretrain_rounds - 1 DAgger
    rounds) and fit its critic to the returns of the last round's behaviour; returns the last fit's mean
    squared errors (normalised action units, normalised value units), each round's mean return (round 0:
    the teacher's own) and the world-steps the teacher simulated (the planner's; 0 for the heuristic)."""
    tc = learner.tc
    actor_params = [p for name, p in learner.actor.named_parameters() if name != "log_std"]
    opt = torch.optim.Adam([{"params": actor_params}, {"params": list(learner.critic.parameters())}],
                           lr=tc.pretrain_lr, eps=tc.adam_eps, foreach=True)
    rounds, fit = [], {}
    agg: dict[str, torch.Tensor] = {}
    simulated = 0
    for r in range(tc.pretrain_rounds):
        teacher = make_teacher(learner, r)
        data = labelled_rollout(learner, r, teacher)
        simulated += getattr(teacher, "simulated_steps", 0)
        rounds.append(float(data["reward"].sum(1).mean()))
        for k in ("obs", "act", "alive"):  # DAgger aggregates the labelled states of every round
            agg[k] = data[k] if k not in agg else torch.cat([agg[k], data[k]], dim=2)
        fit = _fit(learner, opt, agg, data)
    fit["round_returns"] = rounds
    fit["teacher"] = tc.pretrain
    fit["teacher_return"] = rounds[0]
    fit["teacher_simulated_steps"] = simulated
    return fit


def _fit(learner, opt, agg: dict[str, torch.Tensor], last: dict[str, torch.Tensor]) -> dict[str, float]:
    """pretrain_epochs passes: actors on every labelled state so far, critics on the last round's returns."""
    tc, S, C = learner.tc, learner.S, learner.n_critics
    T, W = last["reward"].shape[1:]
    zeros = torch.zeros_like(last["reward"])
    _, ret = gae(last["reward"], zeros, zeros, last["done"], tc.gamma, 1.0)  # Monte-Carlo returns (S, T, W)
    vn = learner.value_norm
    ret_c = ret[:, None].expand(S, C, T, W).reshape(S * C, -1)
    vn.update(ret_c)
    target_v = vn.normalize(ret_c)

    actor, critic = learner.actor, learner.critic
    Pa = actor.pop
    obs = agg["obs"].reshape(Pa, -1, agg["obs"].shape[-1])
    act = agg["act"].reshape(Pa, -1, agg["act"].shape[-1])
    mask = agg["alive"].reshape(Pa, -1).float()
    rows = agg["obs"].shape[2] * W  # actor rows per agent
    state = last["state"].reshape(S, T * W, -1)
    n_mb = max(1, rows // MINIBATCH)
    bc = vloss = torch.zeros(())
    for _ in range(tc.pretrain_epochs):
        interrupts.raise_if_requested()
        perm_a = _perm(learner, obs.shape[1])
        perm_c = _perm(learner, state.shape[1], critic=True)
        for mb_a, mb_c in zip(torch.tensor_split(perm_a, n_mb, dim=1), torch.tensor_split(perm_c, n_mb, dim=1)):
            m = take(mask, mb_a)
            agent = (mb_a // rows) if actor.shared else None
            err = ((actor.mean(take(obs, mb_a), agent) - take(act, mb_a)) ** 2).sum(-1)
            bc = (err * m).sum(1) / m.sum(1).clamp_min(1.0)  # (P_a,) per-member means
            x = take(state, mb_c)
            if C > 1:
                x = x[:, None].expand(-1, C, -1, -1).reshape(-1, x.shape[1], x.shape[2])
            vloss = ((critic(x) - take(target_v, mb_c.repeat_interleave(C, 0))) ** 2).mean(1)
            opt.zero_grad(set_to_none=True)
            (bc.sum() + vloss.sum()).backward()
            opt.step()
    return {"bc_mse": float(bc.detach().mean()), "value_mse": float(vloss.detach().mean())}


def _perm(learner, rows: int, critic: bool = False) -> torch.Tensor:
    """Per-replica shuffles of `rows` (each from the replica's generator), one row per population member."""
    perm = torch.stack([torch.randperm(rows, generator=g) for g in learner.gens])
    if not critic and not learner.actor.shared:
        perm = perm.repeat_interleave(learner.N, 0)
    return perm  # critics: (S, rows); the C critics of a replica read the same rows
