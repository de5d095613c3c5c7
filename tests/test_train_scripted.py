"""The update's hot functions in TorchScript (issue 14, train/networks/scripted.py): compiled, bit for
bit the plain Python functions forward and backward, MAPPO trains to the same bits either way, and
a function TorchScript cannot read runs as Python with a warning."""

from __future__ import annotations

import contextlib
import copy

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.learners.ppo_heads import policy_head, value_head
from tirelay.train.networks import scripted as scripted_mod
from tirelay.train.networks.nets import flat_rows, gather_rows, gaussian_log_prob, pop_mlp
from tirelay.train.networks.scripted import Scripted, lanes_calls, python_only, scripted

ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=10, nfz_mode="destroy", n_nfz=6, battery_mah=400.0)
BASE = dict(worlds=16, rollout_steps=8, epochs=2, minibatches=2, hidden=16, steps=10_000, eps=0.5, seeds=2)


def both(fn: Scripted, make_args):
    """fn's outputs and the gradients of their sum wrt every float input that requires grad, from the
    TorchScript function (as update lanes call it) and from the Python one, on fresh copies of the
    same inputs."""
    results = []
    for run in (fn, fn.python):
        args = make_args()
        with lanes_calls():
            out = run(*args)
        outs = list(out) if isinstance(out, (tuple, list)) else [out]
        leaves = [a for a in args if isinstance(a, torch.Tensor) and a.requires_grad]
        leaves += [t for a in args if isinstance(a, list) for t in a if t.requires_grad]
        loss = sum(o.sum() for o in outs if o.requires_grad)
        grads = torch.autograd.grad(loss, leaves) if leaves and isinstance(loss, torch.Tensor) else ()
        results.append(([o.detach() for o in outs], list(grads)))
    return results


def assert_same_bits(fn: Scripted, make_args) -> None:
    (out_s, grad_s), (out_p, grad_p) = both(fn, make_args)
    assert len(out_s) == len(out_p) and len(grad_s) == len(grad_p)
    for a, b in zip(out_s + grad_s, out_p + grad_p, strict=True):
        assert a.dtype == b.dtype and torch.equal(a, b)


def leaf(*shape, scale=1.0, gen=None):
    return (torch.randn(*shape, generator=gen) * scale).requires_grad_()


def test_the_hot_functions_compile_to_torchscript():
    for fn in (pop_mlp, gather_rows, flat_rows, gaussian_log_prob, policy_head, value_head):
        assert isinstance(fn._compile(), torch.jit.ScriptFunction), fn.__name__


@pytest.mark.parametrize("act", ["tanh", "tanh_torch", "relu"])
@pytest.mark.parametrize("first_bias", [False, True])
def test_pop_mlp_is_the_python_mlp_bit_for_bit(act, first_bias):
    def args():
        g = torch.Generator().manual_seed(0)
        ws = [leaf(3, 7, 16, scale=0.4, gen=g), leaf(3, 16, 16, scale=0.3, gen=g), leaf(3, 16, 2, scale=0.3, gen=g)]
        bs = [leaf(3, 1, 16, gen=g), leaf(3, 1, 16, gen=g), leaf(3, 1, 2, gen=g)]
        fb = leaf(3, 40, 16, gen=g) if first_bias else None
        return [torch.randn(3, 40, 7, generator=g), ws, bs, fb, act]
    # with a gradient, PopMLP runs its written-out backward: pop_mlp serves forwards without one, and
    # autograd cannot go back through the sigmoid tanh's in-place ops
    with torch.no_grad() if act == "tanh" else contextlib.nullcontext():
        assert_same_bits(pop_mlp, args)


def test_row_gathers_and_log_density_are_the_python_ones():
    g = torch.Generator().manual_seed(1)
    idx = torch.stack([torch.randperm(50, generator=g)[:20] for _ in range(3)])
    xs = [torch.randn(3, 50, 4, generator=g), torch.randn(3, 50, generator=g)]
    with lanes_calls():
        flat, gathered = flat_rows(idx, 50), gather_rows(xs, flat_rows(idx, 50), 3, 50, 20)
    assert torch.equal(flat, flat_rows.python(idx, 50))
    for a, b, x in zip(gathered, gather_rows.python(xs, flat, 3, 50, 20), xs):
        assert torch.equal(a, b) and torch.equal(a[1, 5], x[1, idx[1, 5]])

    def args():
        gg = torch.Generator().manual_seed(2)
        return [torch.randn(3, 30, 3, generator=gg), leaf(3, 30, 3, gen=gg), leaf(3, 1, 3, scale=0.5, gen=gg)]
    assert_same_bits(gaussian_log_prob, args)


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("entropy", [False, True])
def test_policy_head_is_the_python_surrogate_bit_for_bit(weighted, entropy):
    def args():
        g = torch.Generator().manual_seed(3)
        act = torch.randn(3, 64, 3, generator=g)
        mean = leaf(3, 64, 3, scale=0.5, gen=g)
        logp_old = (torch.randn(3, 64, generator=g) * 0.3 - 3.0)
        mask = (torch.rand(3, 64, generator=g) > 0.2).float()
        weight = torch.rand(3, 64, generator=g) * 1.2 if weighted else None
        return [act, mean, leaf(3, 1, 3, scale=0.3, gen=g), logp_old, torch.randn(3, 64, generator=g), mask, weight,
                mask.sum(1).clamp_min(1.0), 0.2, 0.01, entropy]
    assert_same_bits(policy_head, args)
    with lanes_calls():
        loss, pl, kl, cf = policy_head(*args())
    assert pl.shape == kl.shape == cf.shape == (3,) and 0.0 < float(cf.max()) <= 1.0  # some ratios clipped


@pytest.mark.parametrize("clipped", [False, True])
def test_value_head_is_the_python_value_loss_bit_for_bit(clipped):
    def args():
        g = torch.Generator().manual_seed(4)
        return [leaf(2, 50, gen=g), torch.randn(2, 50, generator=g),
                torch.randn(2, 50, generator=g) if clipped else None, 0.2, 100]
    assert_same_bits(value_head, args)


@pytest.mark.parametrize("variant", [dict(), dict(share_policy=True, critic_per_agent=True),
                                     dict(algo="mixgreedy", features="rich"), dict(encoder="set")])
def test_mappo_lanes_train_to_the_same_bits_with_torchscript_or_python(variant):
    tc = TrainConfig(**{**BASE, **variant})
    a = MAPPO(ENV, tc, lanes=2)
    b = MAPPO(ENV, tc, lanes=2)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    out_a = [a.iterate() for _ in range(2)]
    with python_only():
        out_b = [b.iterate() for _ in range(2)]
    for x, y in zip(a._params, b._params, strict=True):
        assert torch.equal(x, y)
    assert any(not torch.equal(x, y) for x, y in zip(a._params, MAPPO(ENV, tc)._params))  # it trained
    for ma, mb in zip(out_a, out_b):
        for k in ma:
            assert torch.equal(ma[k], mb[k]) or (ma[k].isnan() == mb[k].isnan()).all(), k


def test_a_function_torchscript_cannot_read_runs_as_python_with_a_warning():
    def needs_python(x: torch.Tensor) -> torch.Tensor:
        try:  # try/except is not TorchScript
            return x * 2
        except RuntimeError:
            return x

    fn = scripted(needs_python)
    with pytest.warns(RuntimeWarning, match="could not compile needs_python"), lanes_calls():
        assert torch.equal(fn(torch.ones(2)), torch.full((2,), 2.0))
    assert fn._compiled is fn.python
    Scripted.instances.remove(fn)


def test_torchscript_can_be_turned_off(monkeypatch):
    monkeypatch.setenv("TIRELAY_TORCHSCRIPT", "0")
    fn = scripted(lambda x: x + 1)
    fn._compile()
    assert fn._compiled is fn.python and not scripted_mod.torchscript_enabled()
    Scripted.instances.remove(fn)


def test_scripted_functions_run_in_torchscript_only_inside_lanes_calls():
    fn = scripted(_plus_one)
    fn._compile()
    calls = []
    plain = fn.python
    fn.python = lambda x: calls.append(1) or plain(x)
    x = torch.ones(3)
    with lanes_calls():
        assert torch.equal(fn(x), torch.full((3,), 2.0)) and calls == []  # an update lane's call: TorchScript
    assert torch.equal(fn(x), torch.full((3,), 2.0)) and calls == [1]  # anywhere else: Python
    Scripted.instances.remove(fn)


def _plus_one(x: torch.Tensor) -> torch.Tensor:
    return x + 1
