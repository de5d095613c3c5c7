"""The strong recipe's parts: distance shaping telescopes, the heuristic kickstart imitates the
heuristic, the evaluation curve is the evaluator's number and leaves training untouched, and the
training curve does not plot early-ending handfuls of episodes as collapses."""

from __future__ import annotations

import csv

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import make_policy
from tirelay.train.checkpoint import TrainedPolicy
from tirelay.train.config import TrainConfig
from tirelay.train.eval_curve import CURVE_SEED, EvalCurve
from tirelay.train.evaluate import evaluate
from tirelay.train.networks.features import distance_potential
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.logger import training_curve
from tirelay.train.learners.pretrain import pretrain
from tirelay.train.runner import train

ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=8)
BASE = dict(algo="mappo", worlds=16, rollout_steps=8, epochs=2, minibatches=2, hidden=16, steps=16 * 8 * 3)


def test_shaping_adds_gamma_phi_next_minus_phi_and_telescopes_over_an_episode():
    learner = MAPPO(ENV, TrainConfig(**BASE, shaping=3.0, gamma=1.0))
    learner.collect()  # T = max_steps: one whole episode of every world, truncated at the last step
    extra = learner._shaped_reward() - learner.ro.reward
    phi0 = distance_potential(learner.ro.state[:, 0], ENV)
    phi_end = distance_potential(learner.ro.final_state[:, -1], ENV)
    assert bool(learner.ro.truncated[:, -1].all())
    torch.testing.assert_close(extra.sum(1), 3.0 * (phi_end - phi0), atol=1e-4, rtol=1e-4)
    assert float(extra.abs().max()) > 1e-3  # the UAVs moved, so the potential changed


def test_no_shaping_leaves_the_reward_as_is():
    learner = MAPPO(ENV, TrainConfig(**BASE))
    learner.collect()
    assert learner._shaped_reward() is learner.ro.reward


@pytest.mark.slow
def test_the_kickstart_clones_the_heuristic():
    cfg = RelayConfig(max_steps=40)
    tc = TrainConfig(algo="mappo", worlds=16, seeds=1, features="rich", pretrain="heuristic", pretrain_worlds=256,
                     pretrain_epochs=30)
    learner = MAPPO(cfg, tc)
    env = RelayEnv(cfg, 64, seed=12345)  # worlds the pretraining never saw
    heur = make_policy("heuristic", cfg)
    low, span = learner.action_map.low, learner.action_map.span

    def gap() -> float:
        env.reset()
        errs = []
        for _ in range(10):
            target = (heur(env) - low) / span * 2 - 1
            mine = (TrainedPolicy(learner.actor, cfg)(env) - low) / span * 2 - 1
            errs.append(((mine - target.clamp(-1, 1)) ** 2).sum(-1).mean())
            env.step(heur(env))
        return float(torch.stack(errs).mean())

    before = gap()
    fit = pretrain(learner)
    after = gap()
    assert after < 0.6 * before, (before, after)
    assert fit["value_mse"] < 0.5  # normalised returns have unit variance: the critic explains most of it


def test_the_planner_kickstart_labels_with_the_planner_and_reports_its_simulated_steps(tmp_path):
    import json

    from tirelay.train.learners.pretrain import labelled_rollout, make_teacher

    tc = TrainConfig(**BASE, pretrain="planner", pretrain_worlds=4, pretrain_rounds=2, pretrain_epochs=1,
                     teacher_candidates=4, teacher_horizon=3)
    learner = MAPPO(ENV, tc)
    teacher = make_teacher(learner, 0)
    assert type(teacher).__name__ == "PlannerPolicy" and teacher.settings.cost == 12
    data = labelled_rollout(learner, 0, teacher)
    env = RelayEnv(ENV, 4, seed=[3_000_017])  # round 0's worlds, acted on with the planner's own labels
    amap, labels = learner.action_map, data["act"][0]
    replay = make_teacher(learner, 0)
    for t in range(ENV.max_steps):
        a = replay(env)
        torch.testing.assert_close(labels[:, t], ((a - amap.low) / amap.span * 2 - 1).clamp(-1, 1).transpose(0, 1))
        env.step(a)
    train(tmp_path / "run", ENV, tc, progress=False)
    fit = json.loads((tmp_path / "run" / "pretrain.json").read_text())
    assert fit["teacher"] == "planner" and len(fit["round_returns"]) == 2
    assert fit["teacher_simulated_steps"] == 2 * 4 * ENV.max_steps * 12


def test_the_eval_curve_is_the_evaluators_number_and_leaves_training_unchanged(tmp_path):
    tc = TrainConfig(**BASE, seeds=2)
    with_curve = train(tmp_path / "a", ENV, tc.replace(eval_every=1, eval_worlds=8), progress=False)
    without = train(tmp_path / "b", ENV, tc.replace(eval_every=0), progress=False)
    for p, q in zip(with_curve.actor.parameters(), without.actor.parameters(), strict=True):
        assert torch.equal(p, q)
    rows = list(csv.DictReader(open(tmp_path / "a" / "metrics.csv")))
    assert all(r["eval_return"] for r in rows) and not any(
        r["eval_return"] for r in csv.DictReader(open(tmp_path / "b" / "metrics.csv")))
    # the last row's eval_return of replica 1 = `evaluate` of replica 1's policy on the curve's worlds
    from tirelay.train.checkpoint import replica_actor, load_checkpoint

    actor = replica_actor(load_checkpoint(tmp_path / "a"), 1)
    stats = evaluate(ENV, lambda s: TrainedPolicy(actor, ENV), 8, seed=CURVE_SEED).summary()
    last = [r for r in rows if r["iteration"] == rows[-1]["iteration"]]
    assert float(last[1]["eval_return"]) == pytest.approx(stats["return"]["mean"], rel=1e-5)
    assert EvalCurve(8)(with_curve)["eval_return"].shape == (2,)


def test_the_training_curve_weights_episodes_over_a_window():
    rows = [{"seed": "0", "env_steps": str(s), "episodes": str(n), "return_mean": str(r)}
            for s, n, r in ((100, 10, 300.0), (200, 1, 80.0), (300, 10, 310.0), (400, 1, 90.0))]
    curve = training_curve(rows, window=200)[0]
    assert sorted(curve) == [200, 400]
    assert curve[200] == pytest.approx((10 * 300 + 80) / 11)
    assert curve[400] == pytest.approx((10 * 310 + 90) / 11)


def test_the_zone_potential_is_zero_outside_and_minus_one_per_uav_share_at_a_centre():
    from tirelay.spec import state_segments
    from tirelay.train.networks.features import nfz_potential

    cfg = RelayConfig(n_uavs=2, n_ground=3, n_nfz=1)
    env = RelayEnv(cfg, 4, seed=0)
    env.reset()
    state = env.state.clone()
    seg = state_segments(cfg)
    zone = state[:, seg["nfz"].slice]  # (W, 3): cx, cy, r
    uav = seg["uav_pos"].start
    state[:, uav:uav + 2] = zone[:, :2]  # UAV 0 at the zone's centre
    away = zone[:, :2] + torch.where(zone[:, :2] < 0.5, 1.0, -1.0) * (zone[:, 2:3] + 0.05)
    state[:, uav + 2:uav + 4] = away.clamp(0, 1)  # UAV 1 outside it
    torch.testing.assert_close(nfz_potential(state, cfg), torch.full((4,), -0.5))
    state[:, uav:uav + 2] = away.clamp(0, 1)
    torch.testing.assert_close(nfz_potential(state, cfg), torch.zeros(4))


def test_the_shield_keeps_planned_positions_out_of_observed_zones_and_leaves_others_alone():
    from tirelay.spec import obs_segments
    from tirelay.train.networks.shield import MARGIN, shield_moves

    cfg = RelayConfig(n_nfz=4)
    env = RelayEnv(cfg, 256, seed=9)
    env.reset()
    act = make_policy("random", cfg, seed=2)(env)
    out = shield_moves(env.obs, act, cfg)
    seg = obs_segments(cfg)["nfz"]
    own = env.obs[..., :2]
    zones = env.obs[..., seg.slice].reshape(256, cfg.n_uavs, seg.count, 4)
    centre, r, present = own[..., None, :] + zones[..., :2], zones[..., 2], zones[..., 3] > 0.5

    def inside(a):
        q = (own + a[..., :2] * cfg.uav_speed_scale).clamp(0, 1)
        return (((q[..., None, :] - centre).norm(dim=-1) < r) & present).any(-1)

    reachable = inside(act) & ((out[..., :2].abs() < cfg.move_max - 1e-6).all(-1))
    # the push can only fail where zones overlap (a rim point of one inside another), rare with 4 zones
    assert int(reachable.sum()) > 10 and float(inside(out)[reachable].float().mean()) < 0.1
    clear = ~inside(act.clone()) & ~inside(out)
    far = (((own + act[..., :2] * cfg.uav_speed_scale)[..., None, :] - centre).norm(dim=-1) > r + MARGIN) | ~present
    untouched = far.all(-1) & ((own + act[..., :2] * cfg.uav_speed_scale) > 0).all(-1) \
        & ((own + act[..., :2] * cfg.uav_speed_scale) < 1).all(-1)
    torch.testing.assert_close(out[untouched], act[untouched])
    torch.testing.assert_close(out[..., 2], act[..., 2])
    assert bool(clear.any())


def test_the_orbit_turns_meaning_to_stay_into_the_heuristics_orbit_and_leaves_real_moves_alone():
    from tirelay.train.networks.shield import orbit_moves

    cfg = RelayConfig(max_steps=30)
    env = RelayEnv(cfg, 4, seed=1)
    for _ in range(7):
        env.step(make_policy("heuristic", cfg)(env))
    act = make_policy("random", cfg, seed=3)(env)
    act[:2, :, :2] = 0.0  # worlds 0-1: every UAV means to stay
    act[2, 0, :2] = 0.5 * cfg.hover_eps / cfg.uav_speed_scale  # a move below the threshold
    out = orbit_moves(env.obs, act, cfg)
    t = float(env.t[0])
    angle = 2.0 * t + torch.arange(cfg.n_uavs, dtype=torch.float32)
    want = torch.stack([torch.cos(angle), torch.sin(angle)], -1) * 1.2 * cfg.hover_eps / cfg.uav_speed_scale
    torch.testing.assert_close(out[0, :, :2], want)
    torch.testing.assert_close(out[2, 0, :2], want[0])
    torch.testing.assert_close(out[3], act[3])  # moves of random actions are long
    torch.testing.assert_close(out[..., 2], act[..., 2])
    res = env.step(out)
    assert float(res.info["p_hover"][:2].max()) == 0.0  # the orbit pays no hover penalty
    assert float(env.step(act).info["p_hover"][:2].min()) == 1.0  # staying still does


@pytest.mark.parametrize("orbit", [False, True])
def test_dagger_rounds_act_through_the_policys_action_map(monkeypatch, orbit):
    """A DAgger round plays the clone as training and evaluation run it: with --orbit an untrained
    actor's near-zero moves become the orbit's steps, so no UAV hovers."""
    import tirelay.train.learners.pretrain as pre

    moves = []

    class Recording(RelayEnv):
        def step(self, actions):
            moves.append(actions[..., :2].norm(dim=-1).clone())
            return super().step(actions)

    monkeypatch.setattr(pre, "RelayEnv", Recording)
    learner = MAPPO(ENV, TrainConfig(**BASE, features="rich", pretrain="heuristic", pretrain_worlds=4, orbit=orbit))
    pre.labelled_rollout(learner, 1, pre.make_teacher(learner, 1))
    step = torch.stack(moves) * ENV.uav_speed_scale  # map units flown per step
    assert bool((step > ENV.hover_eps).all()) == orbit
