"""Adam over one flat buffer per parameter group, bit for bit torch's foreach Adam.

The learners step small population networks, so most of an optimiser step is per-tensor
overhead: torch's foreach ops loop over the tensors on the CPU (a dispatch, a scalar wrapped
into a tensor, an output allocated for each), and torch.optim.Adam adds its bookkeeping
(checks, grouping by device and dtype, two `.item()` per parameter; docs/engineering.md, "Less
Python around the arithmetic", `docs/benchmarks/optim_ab.py` times both). `FlatAdam` moves each
group's parameters into one contiguous buffer (every parameter becomes a view of it, in group
order, so the modules do not notice), keeps the gradients and both moment estimates in buffers
of the same layout, and runs each of Adam's elementwise ops once per group. Adam is elementwise,
so the parameters and the state are the same bits as torch's (tests/test_train_optim.py).
`clip_group` is `nets.clip_grad_norm_per_member` on the flat gradient: the same per-parameter
sums of squares in the same order, one op for the squares and one for the scaling.

Anything off that path runs torch's own step: a parameter without a gradient (and every step
after one, as the parameters' step counts then differ), amsgrad, weight
decay, maximize, fused or capturable, a tensor lr or betas, parameters of other dtypes or
devices. The state dict is torch.optim.Adam's (a parameter's state tensors are views of the
group's buffers), so checkpoints load either way.
"""

from __future__ import annotations

import torch

from tirelay.train.networks.nets import clip_grad_norm_per_member


ADAM_BETAS = (0.9, 0.999)  # torch.optim.Adam's defaults, which the learners keep


def adam_foreach_(groups: list[tuple[list[torch.Tensor], float]], grads: list[torch.Tensor],
                  exp_avg: list[torch.Tensor], exp_avg_sq: list[torch.Tensor], n: float,
                  betas: tuple[float, float], eps: float) -> None:
    """Adam's update after `n` steps, in torch's foreach order, in place: `groups` are (parameters,
    lr) in the order of the flat lists grads / exp_avg / exp_avg_sq (one tensor each per parameter).
    Every op but the last runs once on all groups, as their scalars agree; on CPU a foreach op is the
    plain op per tensor, so a single flat buffer gives torch's bits (FlatAdam) and so do its slices
    (MAPPO's member lanes)."""
    beta1, beta2 = betas
    bias_correction2_sqrt = (1 - beta2 ** n) ** 0.5
    torch._foreach_lerp_(exp_avg, grads, 1 - beta1)
    torch._foreach_mul_(exp_avg_sq, beta2)
    torch._foreach_addcmul_(exp_avg_sq, grads, grads, value=1 - beta2)
    denom = torch._foreach_sqrt(exp_avg_sq)
    torch._foreach_div_(denom, bias_correction2_sqrt)
    torch._foreach_add_(denom, eps)
    k = 0
    for params, lr in groups:
        step_size = (lr / (1 - beta1 ** n)) * -1
        torch._foreach_addcdiv_(params, exp_avg[k:k + len(params)], denom[k:k + len(params)], value=step_size)
        k += len(params)


class _FlatGroup:
    """One parameter group's buffers: parameters, gradients, moments and step counts, with
    every parameter's slice of them as a view of its shape."""

    def __init__(self, params: list[torch.nn.Parameter]) -> None:
        self.params = params
        self.sizes = [p.numel() for p in params]
        self.offsets = [0]
        for n in self.sizes:
            self.offsets.append(self.offsets[-1] + n)
        total = self.offsets[-1]
        self.data = torch.empty(total, dtype=params[0].dtype)
        with torch.no_grad():
            for p, view in zip(params, self.views(self.data)):
                view.copy_(p)
                p.data = view  # the module's parameter now lives in the flat buffer
        self.grad = torch.zeros(total, dtype=params[0].dtype)
        self.grad_views = self.views(self.grad)
        self.exp_avg = torch.zeros(total, dtype=params[0].dtype)
        self.exp_avg_sq = torch.zeros(total, dtype=params[0].dtype)
        self._moment_views = list(zip(self.views(self.exp_avg), self.views(self.exp_avg_sq)))
        self.steps = torch.zeros(len(params), dtype=torch.float32)  # torch's per-parameter step counts
        self.has_state = False  # the optimiser's state of every parameter is its views of these buffers
        self.uneven = False  # some parameters were stepped more often than others (a step skipped some)
        # (P,) members of every parameter (its leading dim) when they agree: per-member clipping
        members = {p.shape[0] if p.dim() else 0 for p in params}
        self.members = members.pop() if len(members) == 1 else 0
        self.member_of: torch.Tensor | None = None
        if self.members:
            self.member_of = torch.cat([torch.arange(self.members).repeat_interleave(n // self.members)
                                        for n in self.sizes])

    def views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        return [flat[a:b].view(p.shape) for p, a, b in zip(self.params, self.offsets, self.offsets[1:])]

    def state_for(self, k: int) -> dict:
        """Parameter k's Adam state as torch keeps it, as views of the buffers."""
        exp_avg, exp_avg_sq = self._moment_views[k]
        return {"step": self.steps[k], "exp_avg": exp_avg, "exp_avg_sq": exp_avg_sq}

    def gather_grads(self) -> bool:
        """Every parameter's gradient into the flat buffer (p.grad then is its view); False if some
        parameter has none (torch's step skips those)."""
        complete = True
        for p, view in zip(self.params, self.grad_views):
            g = p.grad
            if g is None:
                complete = False
            elif g is not view:
                if g.data_ptr() != view.data_ptr():
                    view.copy_(g)
                p.grad = view
        return complete


class FlatAdam(torch.optim.Adam):
    """torch.optim.Adam(foreach=True) on flat per-group buffers; see the module docstring."""

    def __init__(self, params, **kwargs) -> None:
        kwargs.setdefault("foreach", True)
        super().__init__(params, **kwargs)
        self._flat: list[_FlatGroup | None] = [self._flatten(g) for g in self.param_groups]

    def _flatten(self, group: dict) -> _FlatGroup | None:
        params = group["params"]
        if not params:
            return None
        p0 = params[0]
        if any(p.dtype != p0.dtype or p.device != p0.device or p.is_complex() or p.device.type != "cpu"
               for p in params):
            return None
        return _FlatGroup(params)

    def _lean(self, index: int) -> bool:
        group = self.param_groups[index]
        return (self._flat[index] is not None and group["foreach"] and group["weight_decay"] == 0
                and not (group["amsgrad"] or group["maximize"] or group["capturable"] or group["differentiable"]
                         or group["fused"])
                and not torch.is_tensor(group["lr"]) and not any(torch.is_tensor(b) for b in group["betas"]))

    def grad_views(self, index: int) -> list[torch.Tensor]:
        """Where to write group `index`'s gradients (then set them as p.grad): its slices of the flat
        gradient, each shaped as its parameter, so `step` copies nothing; new tensors for a group
        that is not flat."""
        flat = self._flat[index]
        if flat is None:
            return [torch.empty_like(p) for p in self.param_groups[index]["params"]]
        return flat.grad_views

    def zero_grad(self, set_to_none: bool = True) -> None:
        if not set_to_none:
            super().zero_grad(set_to_none=False)
            return
        for group in self.param_groups:
            for p in group["params"]:
                p.grad = None

    def zero_grad_views(self) -> None:
        """Zero every group's flat gradient and make each p.grad its view, so that backward accumulates
        into the buffer (no copy in `step`). Only for losses that reach every parameter: one that gets no
        gradient then steps on zeros, where torch's step would skip it. (Backward's 0 + g is g, but for
        -0.0, which turns +0.0: the same Adam step and the same norms, bit for bit.)"""
        for flat, group in zip(self._flat, self.param_groups):
            if flat is None:
                for p in group["params"]:
                    p.grad = None
                continue
            flat.grad.zero_()
            for p, view in zip(flat.params, flat.grad_views):
                p.grad = view

    def clip_group(self, index: int, max_norm: float) -> torch.Tensor:
        """`clip_grad_norm_per_member` of group `index`'s parameters: (P,) norms before clipping."""
        flat = self._flat[index]
        params = self.param_groups[index]["params"]
        if flat is None or not flat.members or not flat.gather_grads():
            return clip_grad_norm_per_member(params, max_norm)
        P = flat.members
        sums = [sq.view(P, -1).sum(1) for sq in flat.grad.pow(2).split(flat.sizes)]  # per parameter, in order
        norm = torch.stack(sums).sum(0).sqrt()
        scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
        flat.grad.mul_(scale.index_select(0, flat.member_of))
        return norm

    def init_state(self) -> None:
        """Every parameter's state as views of the buffers now, as the first step would make it
        (for those who step slices of the parameters themselves: MAPPO's member lanes)."""
        for flat in self._flat:
            if flat is None:
                raise ValueError("init_state needs every parameter group on the flat path")
            for k, p in enumerate(flat.params):
                if self.state[p].get("exp_avg") is None:
                    self.state[p] = flat.state_for(k)
            flat.has_state = True

    def flat_steps(self) -> float:
        """The step count every parameter shares (ValueError where they differ)."""
        counts = {c for flat in self._flat for c in flat.steps.tolist()}
        if len(counts) != 1:
            raise ValueError(f"the parameters' step counts differ: {sorted(counts)}")
        return counts.pop()

    def set_steps(self, count: float) -> None:
        """Every parameter's step count, for steps taken outside `step` (MAPPO's member lanes)."""
        for flat in self._flat:
            flat.steps.fill_(count)

    def step(self, closure=None):
        if closure is not None:  # torch's semantics for a closure
            return super().step(closure)
        for index, flat in enumerate(self._flat):
            # torch's own step where the flat one does not apply; parameters stepped different numbers
            # of times (after a step that skipped some) need per-parameter bias corrections: torch's too
            if flat is None or flat.uneven or not flat.gather_grads() or not self._lean(index):
                self._torch_step(index)
            else:
                with torch.no_grad():
                    self._flat_step(index)
        return None

    def _flat_step(self, index: int) -> None:
        """One Adam step of group `index`: torch's foreach ops, in its order, each on the whole buffer."""
        flat, group = self._flat[index], self.param_groups[index]
        if not flat.has_state:  # first step: torch's lazy zeros, as views of the buffers
            for k, p in enumerate(flat.params):
                if self.state[p].get("exp_avg") is None:
                    self.state[p] = flat.state_for(k)
            flat.has_state = True
        flat.steps.add_(torch.tensor(1.0), alpha=1.0)
        n = flat.steps[0].item()  # the float32 count, as torch's .item() reads it
        adam_foreach_([([flat.data], group["lr"])], [flat.grad], [flat.exp_avg], [flat.exp_avg_sq], n,
                      group["betas"], group["eps"])

    def _torch_step(self, index: int) -> None:
        """torch's own step for one group (the other groups' gradients hidden from it)."""
        flat = self._flat[index]
        if flat is not None and self._lean(index):  # else torch keeps its own state (e.g. amsgrad's maxima)
            for k, p in enumerate(flat.params):
                if p.grad is not None and self.state[p].get("exp_avg") is None:
                    self.state[p] = flat.state_for(k)  # state in the buffers, so the lean path can follow
            flat.has_state = all(self.state[p].get("exp_avg") is not None for p in flat.params)
        others = self.param_groups[:index] + self.param_groups[index + 1:]
        saved = [[p.grad for p in g["params"]] for g in others]
        for g in others:
            for p in g["params"]:
                p.grad = None
        try:
            super().step()
        finally:
            for g, grads in zip(others, saved):
                for p, grad in zip(g["params"], grads):
                    p.grad = grad
        if flat is not None:
            flat.uneven = len(set(flat.steps.tolist())) > 1

    def load_state_dict(self, state_dict: dict) -> None:
        super().load_state_dict(state_dict)
        for index, flat in enumerate(self._flat):  # torch's loader made new tensors: back into the buffers
            if flat is None:
                continue
            for k, p in enumerate(flat.params):
                loaded = self.state.get(p)
                if not loaded:
                    continue
                views = flat.state_for(k)
                views["step"].copy_(loaded["step"])
                views["exp_avg"].copy_(loaded["exp_avg"])
                views["exp_avg_sq"].copy_(loaded["exp_avg_sq"])
                self.state[p] = {**loaded, **views}
            flat.has_state = all(self.state.get(p) for p in flat.params)
            flat.uneven = len(set(flat.steps.tolist())) > 1
