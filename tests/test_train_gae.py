"""GAE: termination stops bootstrapping, truncation bootstraps from the final state, both cut the recursion."""

from __future__ import annotations

import torch

from tirelay.train.learners.gae import gae, next_values_for


def test_gae_and_returns_match_a_hand_computed_case_with_truncation_and_termination():
    # one world, 5 steps: truncated at t=1 (V(final_state)=25), terminated at t=3, bootstrap V(s_5)=60
    r = torch.tensor([[1.0, 2.0, 3.0, 4.0, 5.0]]).T  # (T, W=1)
    v = torch.tensor([[10.0, 20.0, 30.0, 40.0, 50.0]]).T
    final = torch.tensor([[0.0, 25.0, 0.0, 0.0, 0.0]]).T
    trunc = torch.tensor([[False, True, False, False, False]]).T
    term = torch.tensor([[False, False, False, True, False]]).T
    nxt = next_values_for(v, torch.tensor([60.0]), final, trunc, term)
    assert nxt[:, 0].tolist() == [20.0, 25.0, 40.0, 0.0, 60.0]

    adv, ret = gae(r, v, nxt, trunc | term, gamma=0.9, lam=0.5)
    # δ = [1+18-10, 2+22.5-20, 3+36-30, 4+0-40, 5+54-50] = [9, 4.5, 9, -36, 9]
    # A4 = 9; A3 = -36 (episode ends); A2 = 9 + 0.45*(-36); A1 = 4.5 (ends); A0 = 9 + 0.45*4.5
    want = torch.tensor([11.025, 4.5, -7.2, -36.0, 9.0])
    torch.testing.assert_close(adv[:, 0], want)
    torch.testing.assert_close(ret[:, 0], want + v[:, 0])


def test_gae_broadcasts_over_leading_replica_and_critic_dims():
    g = torch.Generator().manual_seed(0)
    r = torch.randn(2, 1, 6, 4, generator=g)  # (S, C=1, T, W) reward shared by critics
    v = torch.randn(2, 3, 6, 4, generator=g)  # three critics
    nxt = torch.randn(2, 3, 6, 4, generator=g)
    done = torch.rand(2, 1, 6, 4, generator=g) < 0.3
    adv, _ = gae(r, v, nxt, done, 0.99, 0.95)
    for c in range(3):
        a1, _ = gae(r[:, 0], v[:, c], nxt[:, c], done[:, 0], 0.99, 0.95)
        torch.testing.assert_close(adv[:, c], a1)
