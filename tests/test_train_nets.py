"""PopMLP's written-out backward (train/networks/nets.py, `_PopMLPGrad`, issue 14): the same bits as
autograd through the same layers, for the shapes the learners use: thin and one-wide output
layers, a per-row first-layer bias (shared actors), an input that needs its gradient (MASAC's and
MADDPG's critics in the actor step), frozen weights, the three hidden activations (tanh as
2σ(2x) - 1, torch's tanh, relu), on one and two threads; and the tanh as 2σ(2x) - 1 against tanh."""

from __future__ import annotations

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train.checkpoint import configs_of
from tirelay.train.config import TrainConfig
from tirelay.train.networks.nets import PopMLP, _PopMLPGrad, activate_, hidden_activation, pop_mlp


def make(P, B, sizes, act, first_bias, input_grad, frozen, seed=0):
    g = torch.Generator().manual_seed(seed)
    ws = [(torch.randn(P, i, o, generator=g) * (1.5 / i ** 0.5)).requires_grad_(not frozen)
          for i, o in zip(sizes, sizes[1:])]
    bs = [(torch.randn(P, 1, o, generator=g) * 0.1).requires_grad_(not frozen) for o in sizes[1:]]
    x = torch.randn(P, B, sizes[0], generator=g).requires_grad_(input_grad)
    fb = (torch.randn(P, B, sizes[1], generator=g) * 0.1).requires_grad_() if first_bias else None
    return x, ws, bs, fb


def grads_of(forward, P, B, sizes, act, first_bias, input_grad, frozen):
    x, ws, bs, fb = make(P, B, sizes, act, first_bias, input_grad, frozen)
    out = forward(x, ws, bs, fb, act)
    # a loss whose gradient is neither all ones nor contiguous-by-accident: squares and a weighting
    w = torch.linspace(-1.0, 2.0, out.shape[1])[None, :, None]
    loss = ((out * w) ** 2).sum()
    leaves = [t for t in [x, *ws, *bs, fb] if t is not None and t.requires_grad]
    return out.detach(), torch.autograd.grad(loss, leaves)


def function(x, ws, bs, fb, act):
    return _PopMLPGrad.apply(x, fb, act, len(ws), *ws, *bs)


def autograd_layers(x, ws, bs, fb, act):
    """The MLP through autograd's own nodes: each baddbmm, then the activation out of place (torch.tanh and
    torch.relu, or the sigmoid tanh's elementwise Function with tanh's derivative 1 - y²)."""
    f = hidden_activation(act)
    for k, (w, b) in enumerate(zip(ws, bs)):
        x = torch.baddbmm(b if fb is None or k else b + fb, x, w)
        if k < len(ws) - 1:
            x = f(x)
    return x


CASES = [  # (P, B, sizes): MAPPO's actors and critic, MASAC's critic, odd sizes
    (3, 2048, [42, 64, 64, 3]),
    (1, 2048, [40, 64, 64, 1]),
    (2, 1024, [46, 64, 64, 1]),
    (6, 100, [7, 16, 16, 2]),
    (1, 33, [5, 128, 1]),
]


@pytest.mark.slow
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("P, B, sizes", CASES)
def test_written_out_backward_is_autograds_bit_for_bit(threads, P, B, sizes):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for act, first_bias, input_grad, frozen in [("tanh", False, False, False), ("tanh_torch", False, False, False),
                                                    ("relu", False, False, False), ("tanh", True, False, False),
                                                    ("tanh", False, True, False), ("tanh_torch", False, True, True),
                                                    ("relu", True, True, False), ("tanh_torch", True, False, False)]:
            args = (P, B, sizes, act, first_bias, input_grad, frozen)
            out_a, grads_a = grads_of(autograd_layers, *args)
            out_f, grads_f = grads_of(function, *args)
            x, ws, bs, fb = make(*args)
            with torch.no_grad():
                assert torch.equal(pop_mlp.python(x, ws, bs, fb, act), out_f), args  # rollouts' forward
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


def test_the_sigmoid_tanh_is_tanh_within_2e7_and_torch_tanh_is_torchs():
    x = torch.cat([torch.linspace(-20.0, 20.0, 400_001), torch.tensor([0.0, -0.0, 1e-30, -1e-30, 88.0, -88.0, 1e4])])
    exact = torch.tanh(x.double())
    fast = activate_(x.clone(), "tanh")
    assert (fast.double() - exact).abs().max() < 2e-7
    assert fast.abs().max() <= 1.0 and torch.equal(fast[x.abs() > 10], torch.sign(x[x.abs() > 10]))
    assert torch.equal(activate_(x.clone(), "tanh_torch"), torch.tanh(x))
    assert torch.equal(activate_(x.clone(), "relu"), torch.relu(x))
    # the out-of-place form (set encoder) has the same bits, and tanh's derivative 1 - y² (torch's kernel)
    xg = x[::97].clone().requires_grad_()
    y = hidden_activation("tanh")(xg)
    (g,) = torch.autograd.grad(y.sum(), xg)
    y = y.detach()
    assert torch.equal(y, fast[::97]) and torch.allclose(g, 1 - y * y, rtol=0, atol=1e-7) and g.min() >= 0


def test_configs_pick_the_tanh_and_runs_saved_before_it_keep_torchs():
    assert TrainConfig().net_activation == "tanh"
    assert TrainConfig(tanh="torch").net_activation == "tanh_torch"
    assert TrainConfig(activation="relu", tanh="torch").net_activation == "relu"
    saved = TrainConfig().to_dict()
    del saved["tanh"]  # a checkpoint, config.toml or sweep plan written before the field existed
    assert TrainConfig.from_saved(saved).net_activation == "tanh_torch"
    _, tc = configs_of({"env_config": RelayConfig().to_dict(), "train_config": saved})  # an old checkpoint
    assert tc.tanh == "torch"
    assert TrainConfig.from_saved(TrainConfig().to_dict()).tanh == "sigmoid"
    with pytest.raises(ValueError, match="tanh must be one of"):
        TrainConfig(tanh="fast")
    with pytest.raises(ValueError, match="activation must be one of"):
        PopMLP(1, [2, 3], "tanh_fast")
