"""Built-in policies: valid actions, and the heuristic is the floor it claims to be."""

import torch

from tirelay import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import make_policy
from tirelay.rollout import run_policy


def test_every_policy_acts_inside_the_action_box():
    cfg = RelayConfig(n_nfz=6)
    env = RelayEnv(cfg, 16, seed=2)
    low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
    for name in ("random", "hover", "heuristic"):
        a = make_policy(name, cfg, seed=1)(env)
        assert a.shape == (16, cfg.n_uavs, 3)
        assert (a >= low - 1e-6).all() and (a <= high + 1e-6).all(), name


def test_heuristic_clearly_beats_random_and_hover():
    cfg = RelayConfig(max_steps=60)
    means = {}
    for name in ("random", "hover", "heuristic"):
        stats = run_policy(RelayEnv(cfg, 48, seed=5), make_policy(name, cfg, seed=5), cfg.max_steps)
        means[name] = stats.values["return"].mean().item()
        cov = stats.values["coverage"].mean().item()
        if name == "heuristic":
            assert cov > 0.9
    assert means["heuristic"] > 1.5 * max(means["random"], means["hover"])


def test_heuristic_keeps_uavs_out_of_no_fly_zones():
    cfg = RelayConfig(n_nfz=8, nfz_mode="destroy", max_steps=60)
    stats = run_policy(RelayEnv(cfg, 32, seed=4), make_policy("heuristic", cfg), cfg.max_steps)
    assert stats.values["p_nfz"].mean().item() < 0.01
