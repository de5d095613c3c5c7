"""ValueNorm keeps a debiased running mean and variance per critic member."""

from __future__ import annotations

import torch

from tirelay.train.learners.valuenorm import ValueNorm


def test_value_norm_matches_the_debiased_running_moments_per_member():
    beta = 0.9
    vn = ValueNorm(pop=2, beta=beta)
    g = torch.Generator().manual_seed(0)
    batches = [torch.randn(2, 50, generator=g) * torch.tensor([[3.0], [0.5]]) + torch.tensor([[10.0], [-2.0]])
               for _ in range(4)]
    for b in batches:
        vn.update(b)
    w = torch.tensor([(1 - beta) * beta ** (3 - k) for k in range(4)], dtype=torch.float64)
    m1 = sum(wk * b.double().mean(1) for wk, b in zip(w, batches)) / w.sum()
    m2 = sum(wk * (b.double() ** 2).mean(1) for wk, b in zip(w, batches)) / w.sum()
    mean, std = vn.stats()
    torch.testing.assert_close(mean, m1.float())
    torch.testing.assert_close(std, (m2 - m1 ** 2).sqrt().float())


def test_normalize_and_denormalize_are_inverse_and_standardise():
    vn = ValueNorm(pop=3, beta=0.5)
    x = torch.randn(3, 1000, generator=torch.Generator().manual_seed(1)) * 7 + 40
    vn.update(x)
    z = vn.normalize(x)
    torch.testing.assert_close(z.mean(1), torch.zeros(3), atol=1e-4, rtol=0)
    torch.testing.assert_close(z.std(1), torch.ones(3), atol=1e-2, rtol=0)
    torch.testing.assert_close(vn.denormalize(z), x, atol=1e-3, rtol=1e-5)


def test_value_norm_is_the_identity_before_any_update_or_when_disabled():
    x = torch.randn(2, 5)
    assert torch.equal(ValueNorm(2).normalize(x), x)
    off = ValueNorm(2, enabled=False)
    off.update(x + 100)
    assert torch.equal(off.normalize(x), x)
