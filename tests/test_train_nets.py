"""PopMLP's written-out backward (train/networks/nets.py, `_PopMLPGrad`, issue 14): the same bits as
autograd through the plain `pop_mlp`, for the shapes the learners use: thin and one-wide output
layers, a per-row first-layer bias (shared actors), an input that needs its gradient (MASAC's and
MADDPG's critics in the actor step), frozen weights, tanh and relu, on one and two threads."""

from __future__ import annotations

import pytest
import torch

from tirelay.train.networks.nets import PopMLP, _PopMLPGrad, pop_mlp


def make(P, B, sizes, relu, first_bias, input_grad, frozen, seed=0):
    g = torch.Generator().manual_seed(seed)
    ws = [(torch.randn(P, i, o, generator=g) * (1.5 / i ** 0.5)).requires_grad_(not frozen)
          for i, o in zip(sizes, sizes[1:])]
    bs = [(torch.randn(P, 1, o, generator=g) * 0.1).requires_grad_(not frozen) for o in sizes[1:]]
    x = torch.randn(P, B, sizes[0], generator=g).requires_grad_(input_grad)
    fb = (torch.randn(P, B, sizes[1], generator=g) * 0.1).requires_grad_() if first_bias else None
    return x, ws, bs, fb


def grads_of(forward, P, B, sizes, relu, first_bias, input_grad, frozen):
    x, ws, bs, fb = make(P, B, sizes, relu, first_bias, input_grad, frozen)
    out = forward(x, ws, bs, fb, relu)
    # a loss whose gradient is neither all ones nor contiguous-by-accident: squares and a weighting
    w = torch.linspace(-1.0, 2.0, out.shape[1])[None, :, None]
    loss = ((out * w) ** 2).sum()
    leaves = [t for t in [x, *ws, *bs, fb] if t is not None and t.requires_grad]
    return out.detach(), torch.autograd.grad(loss, leaves)


def function(x, ws, bs, fb, relu):
    return _PopMLPGrad.apply(x, fb, relu, len(ws), *ws, *bs)


CASES = [  # (P, B, sizes): MAPPO's actors and critic, MASAC's critic, odd sizes
    (3, 2048, [42, 64, 64, 3]),
    (1, 2048, [40, 64, 64, 1]),
    (2, 1024, [46, 64, 64, 1]),
    (6, 100, [7, 16, 16, 2]),
    (1, 33, [5, 128, 1]),
]


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("P, B, sizes", CASES)
def test_written_out_backward_is_autograds_bit_for_bit(threads, P, B, sizes):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for relu, first_bias, input_grad, frozen in [(False, False, False, False), (True, False, False, False),
                                                     (False, True, False, False), (False, False, True, False),
                                                     (False, False, True, True), (True, True, True, False)]:
            args = (P, B, sizes, relu, first_bias, input_grad, frozen)
            out_a, grads_a = grads_of(pop_mlp.python, *args)
            out_f, grads_f = grads_of(function, *args)
            assert torch.equal(out_a, out_f), args
            assert len(grads_a) == len(grads_f) > 0
            for a, f in zip(grads_a, grads_f, strict=True):
                assert a.shape == f.shape and torch.equal(a, f), args
    finally:
        torch.set_num_threads(before)


def test_pop_mlp_module_uses_the_written_out_backward_only_where_there_is_one():
    mlp = PopMLP(2, [5, 8, 3])
    for p in mlp.parameters():
        torch.nn.init.normal_(p, std=0.5)
    x = torch.randn(2, 11, 5)
    out = mlp(x)
    assert type(out.grad_fn).__name__ == "_PopMLPGradBackward"
    with torch.no_grad():
        assert torch.equal(mlp(x), out.detach())  # the plain forward: the same bits
    out.square().sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in mlp.parameters())
