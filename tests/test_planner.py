"""The planner: plans on branched worlds beat the heuristic they start from, cost what they say,
and leave the real worlds to the real step."""

from __future__ import annotations

import json

import pytest
import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.planner import PlannerPolicy, PlannerSettings
from tirelay.policies import HeuristicPolicy
from tirelay.rollout import run_policy

SMALL = RelayConfig(max_steps=40)


def episode_returns(policy, cfg=SMALL, worlds=8, seed=11):
    stats = run_policy(RelayEnv(cfg, worlds, seed=seed), policy, cfg.max_steps)
    return stats.values["return"][stats.worlds.argsort()]


def test_the_planner_beats_the_heuristic_on_the_same_worlds():
    heuristic = episode_returns(HeuristicPolicy(SMALL))
    planner = PlannerPolicy(SMALL, seed=0, candidates=8, horizon=5)
    planned = episode_returns(planner)
    gain = planned - heuristic
    assert gain.mean() > 0.05 * heuristic.mean(), (planned, heuristic)
    assert (gain > 0).sum() >= 7
    assert planner.simulated_steps == SMALL.max_steps * planner.settings.cost * 8


def test_planning_leaves_the_real_worlds_as_they_were():
    env = RelayEnv(SMALL, 3, seed=2)
    before = {name: getattr(env, name).clone() for name in ("uav_pos", "battery_mah", "gp_pos", "t", "explore")}
    obs = env.obs.clone()
    PlannerPolicy(SMALL, candidates=4, horizon=3)(env)
    for name, value in before.items():
        assert torch.equal(getattr(env, name), value), name
    assert torch.equal(env.obs, obs)


def test_the_planners_actions_are_valid_and_repeatable_from_its_seed():
    cfg = RelayConfig(max_steps=20, altitude_mode="action", channel="a2g")
    acts = []
    for _ in range(2):
        env = RelayEnv(cfg, 2, seed=5)
        planner = PlannerPolicy(cfg, seed=3, candidates=4, horizon=3, iterations=2)
        a = [planner(env)]
        env.step(a[0])
        a.append(planner(env))
        acts.append(torch.stack(a))
    assert acts[0].shape == (2, 2, cfg.n_uavs, 4)
    assert torch.equal(acts[0], acts[1])
    low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
    assert ((acts[0] >= low - 1e-6) & (acts[0] <= high + 1e-6)).all()


@pytest.mark.parametrize("knobs, words", [
    ({"candidates": 1}, "candidates must be an integer >= 2, got 1"),
    ({"horizon": 0}, "horizon must be an integer >= 1"),
    ({"elite": 1.5}, "elite must be a fraction in (0, 1]"),
])
def test_bad_planner_settings_say_what_is_allowed(knobs, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        PlannerPolicy(SMALL, **knobs)
    assert PlannerSettings(candidates=16, horizon=10, iterations=2, futures=3).cost == 16 * 10 * 2 * 3


def test_eval_compares_the_planner_with_the_heuristic_world_by_world(tmp_path, capsys):
    from tirelay.cli import main

    out = tmp_path / "eval.json"
    argv = ["eval", "--policy", "heuristic", "planner", "--episodes", "6", "--plan-candidates", "4",
            "--plan-horizon", "3", "--set", "max_steps=12", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "return, planner - heuristic on the same worlds:" in text
    assert "K=4 candidates x H=3 steps x 1 iteration(s) x 1 future(s) = 12 simulated world-steps" in text
    data = json.loads(out.read_text())
    pair = data["paired"]["planner - heuristic"]
    diff = data["metrics"]["planner"]["return"]["mean"] - data["metrics"]["heuristic"]["return"]["mean"]
    assert pair["n"] == 6 and pair["diff"] == pytest.approx(diff)
    assert data["planner"]["cost"] == 12 and data["planner"]["simulated_world_steps"] == 12 * 12 * 6


def test_the_planner_says_which_envs_it_can_branch():
    from tirelay.reference import ReferenceEnv

    with pytest.raises(TypeError, match="the planner branches RelayEnv worlds"):
        PlannerPolicy(SMALL, candidates=2, horizon=1)(ReferenceEnv(SMALL, 2))
