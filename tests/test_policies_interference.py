"""The heuristic under co-channel interference (docs/model.md §14): it chooses the powers
together, which pays on the same worlds, and it is the old heuristic wherever nothing interferes."""

import pytest
import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.planner import PlannerPolicy
from tirelay.policies import make_policy
from tirelay.rollout import paired_gain
from tirelay.train.evaluate import evaluate

COCHANNEL = RelayConfig(interference="cochannel")


def blind_and_aware_actions(cfg: RelayConfig, steps: int = 6):
    env = RelayEnv(cfg, 8, seed=3)
    blind = make_policy("heuristic", cfg, interference_aware=False)
    aware = make_policy("heuristic", cfg)
    pairs = []
    for _ in range(steps):
        a, b = blind(env), aware(env)
        pairs.append((a, b))
        env.step(b)
    return pairs


def test_without_interference_the_heuristic_is_the_interference_blind_one_bit_for_bit():
    for a, b in blind_and_aware_actions(RelayConfig(n_nfz=4)):
        assert torch.equal(a, b)


def test_under_cochannel_only_the_powers_change():
    pairs = blind_and_aware_actions(COCHANNEL)
    for a, b in pairs:
        assert torch.equal(a[..., :2], b[..., :2])
    assert any(not torch.equal(a[..., 2], b[..., 2]) for a, b in pairs)


@pytest.mark.parametrize("changes", [{}, {"channel": "a2g", "altitude_mode": "action", "n_channels": 2}])
def test_the_aware_heuristic_and_its_shifted_plans_act_inside_the_action_box(changes):
    cfg = COCHANNEL.replace(n_nfz=5, **changes)
    env = RelayEnv(cfg, 8, seed=1)
    low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
    heuristic = make_policy("heuristic", cfg)
    shift = torch.randn(8, cfg.n_uavs, cfg.act_dim, generator=torch.Generator().manual_seed(0))
    for _ in range(4):
        for a in (heuristic(env), heuristic(env, shift=shift)):
            assert a.shape == (8, cfg.n_uavs, cfg.act_dim)
            assert bool(((a >= low - 1e-6) & (a <= high + 1e-6)).all())
        env.step(a)


def test_the_planner_plans_around_the_aware_heuristic():
    env = RelayEnv(COCHANNEL, 2, seed=0)
    planner = PlannerPolicy(COCHANNEL, candidates=3, horizon=2)
    a = planner(env)
    assert a.shape == (2, COCHANNEL.n_uavs, 3) and bool(torch.isfinite(a).all())


@pytest.mark.slow
def test_on_one_shared_channel_the_aware_heuristic_beats_the_blind_one_on_the_same_worlds():
    # 32 paired worlds; measured +4.6% (+18.0 ± 1.7 return) on 128 (docs/model-notes.md)
    blind = evaluate(COCHANNEL, lambda s: make_policy("heuristic", COCHANNEL, s, interference_aware=False), 32)
    aware = evaluate(COCHANNEL, lambda s: make_policy("heuristic", COCHANNEL, s), 32)
    gain = paired_gain(blind, aware)
    assert gain["n"] == 32
    assert gain["diff"] > 5.0 and gain["p"] < 0.01, gain
