"""FlatAdam (train/learners/optim.py) against torch.optim.Adam: the same bits, step for step."""

import pytest
import torch

from tirelay.train.learners.optim import FlatAdam
from tirelay.train.networks.nets import clip_grad_norm_per_member

ACTOR = [(3, 1, 3), (3, 42, 64), (3, 64, 64), (3, 64, 3), (3, 1, 64), (3, 1, 64), (3, 1, 3)]
CRITIC = [(2, 40, 64), (2, 64, 64), (2, 64, 1), (2, 1, 64), (2, 1, 64), (2, 1, 1)]


def _params(shapes, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.nn.Parameter(0.1 * torch.randn(s, generator=g)) for s in shapes]


def _pair(**kw):
    """Two identical parameter sets, one under torch's Adam and one under FlatAdam."""
    a, c = _params(ACTOR), _params(CRITIC, 1)
    fa, fc = _params(ACTOR), _params(CRITIC, 1)
    ref = torch.optim.Adam([{"params": a, "lr": 3e-4}, {"params": c, "lr": 1e-3}], eps=1e-5, foreach=True, **kw)
    flat = FlatAdam([{"params": fa, "lr": 3e-4}, {"params": fc, "lr": 1e-3}], eps=1e-5, **kw)
    return (ref, a, c), (flat, fa, fc)


def _grads(gen, shapes):
    # magnitudes from 1e-8 to 1: Adam's denominators and the clip both see small and large values
    return [torch.randn(s, generator=gen) * 10.0 ** -torch.randint(0, 9, (1,), generator=gen).item() for s in shapes]


def _give(pairs, skip=lambda k: False):
    """Fresh gradients for both optimisers' parameters: pairs of (parameters, gradients)."""
    for ps, gs in pairs:
        for k, (p, g) in enumerate(zip(ps, gs)):
            p.grad = None if skip(k) else g.clone()


def _assert_same(xs, ys):
    for x, y in zip(xs, ys, strict=True):
        assert torch.equal(x, y), (x - y).abs().max()


def test_steps_and_clip_match_torch_adam_bit_for_bit():
    (ref, a, c), (flat, fa, fc) = _pair()
    gen = torch.Generator().manual_seed(2)
    for it in range(200):
        ga, gc = _grads(gen, ACTOR), _grads(gen, CRITIC)
        _give(((a, ga), (c, gc), (fa, ga), (fc, gc)))
        _assert_same([clip_grad_norm_per_member(a, 0.5), clip_grad_norm_per_member(c, 0.5)],
                     [flat.clip_group(0, 0.5), flat.clip_group(1, 0.5)])
        _assert_same([p.grad for p in a + c], [p.grad for p in fa + fc])
        for opt in (ref, flat):
            opt.param_groups[0]["lr"] = 3e-4 * (1 - it / 400)  # annealed, as the learners do
        ref.step()
        flat.step()
        _assert_same(a + c, fa + fc)
    r, f = ref.state_dict(), flat.state_dict()
    assert r["param_groups"] == f["param_groups"]
    for k, state in r["state"].items():
        _assert_same([state[n] for n in ("step", "exp_avg", "exp_avg_sq")],
                     [f["state"][k][n] for n in ("step", "exp_avg", "exp_avg_sq")])


def test_parameters_live_in_the_flat_buffer_so_the_module_sees_each_step():
    mlp = torch.nn.Linear(4, 3)
    opt = FlatAdam(mlp.parameters(), lr=0.1)
    before = mlp.weight.detach().clone()
    mlp(torch.ones(2, 4)).sum().backward()
    opt.step()
    assert not torch.equal(mlp.weight, before)
    flat = opt._flat[0]
    assert mlp.weight.data_ptr() == flat.data.data_ptr()  # the first parameter starts the buffer
    assert torch.equal(flat.data[:12].view(3, 4), mlp.weight.detach())


def test_a_parameter_without_gradient_is_skipped_as_torch_skips_it():
    (ref, a, c), (flat, fa, fc) = _pair()
    gen = torch.Generator().manual_seed(3)
    for it in range(6):
        ga, gc = _grads(gen, ACTOR), _grads(gen, CRITIC)
        # every other step the first parameter of each network gets no gradient
        _give(((a, ga), (c, gc), (fa, ga), (fc, gc)), skip=lambda k: it % 2 and k == 0)
        ref.step()
        flat.step()
        _assert_same(a + c, fa + fc)
    # its step count fell behind the others'; the steps that follow use each parameter's own count
    assert flat.state[fa[0]]["step"].item() == 3 and flat.state[fa[1]]["step"].item() == 6
    _assert_same([ref.state[p]["exp_avg"] for p in a], [flat.state[p]["exp_avg"] for p in fa])


def test_state_dict_moves_between_torch_adam_and_flat_adam():
    (ref, a, c), (flat, fa, fc) = _pair()
    gen = torch.Generator().manual_seed(4)

    def step(opt, ps, grads):
        opt.zero_grad()
        for p, g in zip(ps, grads):
            p.grad = g.clone()
        opt.step()

    for _ in range(5):
        grads = _grads(gen, ACTOR) + _grads(gen, CRITIC)
        step(ref, a + c, grads)
        step(flat, fa + fc, grads)
    # a fresh FlatAdam resumes from torch's state, a fresh torch Adam from FlatAdam's
    ra, rc = [p.detach().clone().requires_grad_() for p in a], [p.detach().clone().requires_grad_() for p in c]
    resumed = FlatAdam([{"params": ra, "lr": 3e-4}, {"params": rc, "lr": 1e-3}], eps=1e-5)
    resumed.load_state_dict(ref.state_dict())
    ta, tc = [p.detach().clone().requires_grad_() for p in fa], [p.detach().clone().requires_grad_() for p in fc]
    back = torch.optim.Adam([{"params": ta, "lr": 3e-4}, {"params": tc, "lr": 1e-3}], eps=1e-5, foreach=True)
    back.load_state_dict(flat.state_dict())
    for _ in range(5):
        grads = _grads(gen, ACTOR) + _grads(gen, CRITIC)
        for opt, ps in ((ref, a + c), (resumed, ra + rc), (back, ta + tc)):
            step(opt, ps, grads)
    _assert_same(a + c, ra + rc)
    _assert_same(a + c, ta + tc)
    assert resumed.state[ra[1]]["exp_avg"].data_ptr() != ref.state[a[1]]["exp_avg"].data_ptr()


@pytest.mark.parametrize("options", [{"amsgrad": True}, {"weight_decay": 0.01}, {"maximize": True}])
def test_options_off_the_flat_path_run_torch_step(options):
    (ref, a, c), (flat, fa, fc) = _pair(**options)
    gen = torch.Generator().manual_seed(5)
    for _ in range(4):
        grads = _grads(gen, ACTOR) + _grads(gen, CRITIC)
        for opt, ps in ((ref, a + c), (flat, fa + fc)):
            opt.zero_grad()
            for p, g in zip(ps, grads):
                p.grad = g.clone()
            opt.step()
    _assert_same(a + c, fa + fc)


def test_gradients_written_into_the_grad_views_are_stepped_without_a_copy():
    (ref, a, c), (flat, fa, fc) = _pair()
    gen = torch.Generator().manual_seed(6)
    grads = _grads(gen, ACTOR) + _grads(gen, CRITIC)
    for p, g in zip(a + c, grads):
        p.grad = g.clone()
    for p, view, g in zip(fa + fc, flat.grad_views(0) + flat.grad_views(1), grads):
        p.grad = view.copy_(g)
    ref.step()
    flat.step()
    _assert_same(a + c, fa + fc)
    assert all(p.grad is v for p, v in zip(fa, flat.grad_views(0)))


# ------------------------------------------------------------------ in the learners
class _TorchAdam(torch.optim.Adam):
    """torch's Adam with the calls the learners make of FlatAdam, done as before FlatAdam."""

    def clip_group(self, index, max_norm):
        return clip_grad_norm_per_member(self.param_groups[index]["params"], max_norm)

    def grad_views(self, index):
        return [torch.empty_like(p) for p in self.param_groups[index]["params"]]

    def zero_grad_views(self):
        self.zero_grad(set_to_none=True)


def _with_torch_adam(learner):
    for name in ("opt", "actor_opt", "critic_opt", "alpha_opt"):
        if hasattr(learner, name):
            opt = getattr(learner, name)
            groups = [{"params": g["params"], "lr": g["lr"]} for g in opt.param_groups]
            setattr(learner, name, _TorchAdam(groups, eps=opt.defaults["eps"], foreach=True))
    return learner


@pytest.mark.parametrize("algo,lanes,extra", [
    ("mappo", 1, {}), ("mappo", 2, {}), ("mixgreedy", 2, {"critic_per_agent": True}),
    ("masac", 1, {"warmup_steps": 32, "batch_size": 32}), ("maddpg", 1, {"warmup_steps": 32, "batch_size": 32})])
def test_learners_train_to_the_same_bits_with_flat_adam_as_with_torch_adam(algo, lanes, extra):
    from tirelay.config import RelayConfig
    from tirelay.train.algos import make_learner
    from tirelay.train.config import TrainConfig

    env = RelayConfig(n_uavs=2, n_ground=3, max_steps=10, nfz_mode="destroy", n_nfz=6, battery_mah=400.0)
    tc = TrainConfig.from_dict({"algo": algo, "worlds": 16, "rollout_steps": 8, "hidden": 16, "steps": 10_000,
                                "seeds": 2, "epochs": 2, "minibatches": 2, **extra})
    flat, ref = make_learner(env, tc, lanes=lanes), _with_torch_adam(make_learner(env, tc, lanes=lanes))
    for _ in range(3):
        m_flat, m_ref = flat.iterate(), ref.iterate()
    for k in m_ref:
        assert torch.equal(m_flat[k], m_ref[k]) or (m_flat[k].isnan() & m_ref[k].isnan()).all(), k
    a, b = flat.state_dict(), ref.state_dict()
    for net in ("actor", "critic"):
        _assert_same(list(a[net].values()), list(b[net].values()))
    assert not all(torch.equal(x, y) for x, y in zip(a["actor"].values(),
                                                      make_learner(env, tc).state_dict()["actor"].values()))
