"""Population networks: P independent MLPs in one module, evaluated with one batched matmul per layer.

Every weight has a leading population dimension P (replicas x agents for independent
actors, replicas for a shared actor or critic), so S seeds of N agents cost the same
Python as one. Inputs are (P, B, in), outputs (P, B, out).
"""

from __future__ import annotations

import math
from typing import List, Optional

import torch
from torch import nn

from tirelay.train.networks.scripted import scripted

LOG_2PI = math.log(2 * math.pi)


# TorchScript reads no module globals: LOG_2PI comes in as a default argument (a constant to it)
def _gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor,
                       log_2pi: float = LOG_2PI) -> torch.Tensor:
    """Diagonal Gaussian log-density summed over the last dim (log_std broadcasts)."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z * z - log_std).sum(-1) - 0.5 * actions.shape[-1] * log_2pi


def _gaussian_entropy(log_std: torch.Tensor, log_2pi: float = LOG_2PI) -> torch.Tensor:
    """(P,) entropy of each member's diagonal Gaussian, log_std (P, 1, act_dim)."""
    return (log_std[:, 0, :] + 0.5 * (1.0 + log_2pi)).sum(-1)


gaussian_log_prob = scripted(_gaussian_log_prob)


@scripted
def flat_rows(idx: torch.Tensor, B: int) -> torch.Tensor:
    """Rows idx (P, m) of each member's B rows as one flat index into the P x B rows."""
    return (idx + torch.arange(idx.shape[0])[:, None] * B).reshape(-1)


@scripted
def gather_rows(xs: List[torch.Tensor], flat: torch.Tensor, P: int, B: int, m: int) -> List[torch.Tensor]:
    """Rows `flat` (P x m flat indices into P x B) of each (P, B, ...) tensor -> (P, m, ...) tensors."""
    out: List[torch.Tensor] = []
    for x in xs:
        tail = list(x.shape[2:])
        out.append(x.reshape([P * B] + tail).index_select(0, flat).view([P, m] + tail))
    return out


HIDDEN_ACTIVATIONS = ("tanh", "tanh_torch", "relu")  # TrainConfig.net_activation


def activate_(x: torch.Tensor, act: str) -> torch.Tensor:
    """A hidden activation in place: 'relu'; 'tanh' as 2 σ(2x) - 1, within 2e-7 of tanh (on some CPUs torch's
    sigmoid costs a quarter of its tanh: `python docs/benchmarks/tanh_speed.py`); 'tanh_torch' as torch.tanh.
    The derivative of both tanhs is taken as 1 - y² of the output y (`_tanh_backward`)."""
    if act == "relu":
        return torch.relu_(x)
    if act == "tanh_torch":
        return torch.tanh_(x)
    return x.mul_(2.0).sigmoid_().mul_(2.0).sub_(1.0)


@scripted
def pop_mlp(x: torch.Tensor, weights: List[torch.Tensor], biases: List[torch.Tensor],
            first_bias: Optional[torch.Tensor], act: str) -> torch.Tensor:
    """(P, B, in) -> (P, B, out) through P MLPs, one baddbmm per layer; `first_bias` (P, B, hidden)
    is added to the first layer's bias; `act` one of HIDDEN_ACTIVATIONS."""
    last = len(weights) - 1
    for k in range(len(weights)):
        b = biases[k]
        if first_bias is not None and k == 0:
            b = b + first_bias
        x = torch.baddbmm(b, x, weights[k])
        if k < last:  # in place: the matmul's output is still in cache and nothing else reads it
            x = activate_(x, act)
    return x


_tanh_backward = torch.ops.aten.tanh_backward.grad_input
_threshold_backward = torch.ops.aten.threshold_backward.grad_input


class _PopMLPGrad(torch.autograd.Function):
    """`pop_mlp` with its backward written out: the same ops as autograd's nodes for baddbmm, tanh
    and relu, the sigmoid tanh's derivative as tanh's (so the same bits as autograd through those layers,
    tests/test_train_nets.py), but each activation's backward in place
    on the incoming gradient, and a thin layer's weight gradient as (gᵀ h)ᵀ, which MKL computes
    several times faster than hᵀ g with the same sums (`python docs/benchmarks/mlp_backward.py`)."""

    @staticmethod
    def forward(ctx, x, first_bias, act, n, *params):
        weights, biases = params[:n], params[n:]
        hs = [x]  # every layer's input
        for k in range(n):
            b = biases[k] if first_bias is None or k else biases[0] + first_bias
            x = torch.baddbmm(b, x, weights[k])
            if k < n - 1:
                x = activate_(x, act)
                hs.append(x)
        ctx.relu, ctx.n = act == "relu", n
        ctx.save_for_backward(*hs, *weights)
        return x

    @staticmethod
    def backward(ctx, g):
        n, need = ctx.n, ctx.needs_input_grad
        saved = ctx.saved_tensors
        hs, weights = saved[:n], saved[n:]
        grad_w: list[torch.Tensor | None] = [None] * n
        grad_b: list[torch.Tensor | None] = [None] * n
        grad_x = grad_first = None
        for k in range(n - 1, -1, -1):
            h = hs[k]
            if need[4 + k]:
                if g.shape[2] < h.shape[2]:
                    grad_w[k] = g.transpose(1, 2).bmm(h).transpose(1, 2)
                else:
                    grad_w[k] = h.transpose(1, 2).bmm(g)
            if need[4 + n + k]:
                grad_b[k] = g.sum(1, keepdim=True)
            if k == 0:
                grad_first = g if need[1] else None
                if not need[0]:
                    break
            # a one-wide layer's input gradient is an outer product: the matmul's one product per entry
            g = g * weights[k].transpose(1, 2) if g.shape[2] == 1 else g.bmm(weights[k].transpose(1, 2))
            if k > 0:
                g = _threshold_backward(g, h, 0, grad_input=g) if ctx.relu else _tanh_backward(g, h, grad_input=g)
            else:
                grad_x = g
        return (grad_x, grad_first, None, None, *grad_w, *grad_b)


class _Tanh(torch.autograd.Function):
    """`activate_(x, 'tanh')` out of place, with tanh's derivative 1 - y² as in `_PopMLPGrad`."""

    @staticmethod
    def forward(ctx, x):
        y = activate_(x.clone(), "tanh")
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, g):
        return torch.ops.aten.tanh_backward(g, ctx.saved_tensors[0])


def hidden_activation(act: str):
    """The out-of-place function of one of HIDDEN_ACTIVATIONS (for networks other than PopMLP's layers)."""
    return {"relu": torch.relu, "tanh_torch": torch.tanh, "tanh": _Tanh.apply}[act]


class Rows:
    """Rows idx (P, m) of each member of tensors with B rows per member: the flat index computed
    once, then one index_select per tensor, `rows(x)`: (P, B, ...) -> (P, m, ...), or for several
    tensors in one call, `rows.many(x, y, ...)`. A PPO minibatch and
    a replay sample read half a dozen tensors or more with the same rows."""

    def __init__(self, idx: torch.Tensor, B: int) -> None:
        self.P, self.B, self.m = idx.shape[0], B, idx.shape[1]
        self.flat = flat_rows(idx, B)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.many(x)[0]

    def many(self, *xs: torch.Tensor) -> list[torch.Tensor]:
        """The rows of each of `xs`, in one call."""
        for x in xs:
            if x.shape[:2] != (self.P, self.B):
                raise ValueError(f"rows of ({self.P}, {self.B}, ...) tensors, got {tuple(x.shape)}")
        return gather_rows(list(xs), self.flat, self.P, self.B, self.m)


def take(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows idx (P, m) of each member of x (P, B, ...) -> (P, m, ...), one index_select."""
    return Rows(idx, x.shape[1])(x)


def copy_members(one: nn.Module, full: nn.Module, rows: slice) -> nn.Module:
    """Fill the one-replica module `one` with population rows `rows` of `full` (same architecture)."""
    with torch.no_grad():
        for p_one, p_full in zip(one.parameters(), full.parameters(), strict=True):
            p_one.copy_(p_full[rows])
    return one


class PopMLP(nn.Module):
    """P MLPs `in -> hidden x layers -> out`. weights[k]: (P, in_k, out_k); biases[k]: (P, 1, out_k);
    `activation` one of HIDDEN_ACTIVATIONS."""

    def __init__(self, pop: int, sizes: list[int], activation: str = "tanh") -> None:
        super().__init__()
        if activation not in HIDDEN_ACTIVATIONS:
            raise ValueError(f"activation must be one of {HIDDEN_ACTIVATIONS}, got {activation!r}")
        self.pop, self.sizes = pop, list(sizes)
        self.weights = nn.ParameterList(nn.Parameter(torch.empty(pop, i, o)) for i, o in zip(sizes, sizes[1:]))
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(pop, 1, o)) for o in sizes[1:])
        self.act = activation

    def init_member(self, p: int, gen: torch.Generator, out_gain: float, extra_in: torch.Tensor | None = None) -> None:
        """Orthogonal init of member p (hidden gain sqrt(2), last layer `out_gain`, biases 0).

        `extra_in` (n, hidden) is initialised as further input rows of the first layer
        (the one-hot agent id's weights: the first layer is orthogonal over obs + id)."""
        with torch.no_grad():
            for k, w in enumerate(self.weights):
                gain = out_gain if k == len(self.weights) - 1 else math.sqrt(2)
                if k == 0 and extra_in is not None:
                    full = torch.empty(w.shape[1] + extra_in.shape[0], w.shape[2])
                    nn.init.orthogonal_(full, gain, generator=gen)
                    w[p].copy_(full[:w.shape[1]])
                    extra_in.copy_(full[w.shape[1]:])
                else:
                    nn.init.orthogonal_(w[p], gain, generator=gen)
                self.biases[k][p].zero_()

    def forward(self, x: torch.Tensor, first_bias: torch.Tensor | None = None) -> torch.Tensor:
        """x: (P, B, in) -> (P, B, out). `first_bias` (P, B, hidden) is added to the first layer."""
        weights, biases = list(self.weights), list(self.biases)
        if not torch.is_grad_enabled():  # rollouts, targets, evaluation: no backward to write out
            return pop_mlp(x, weights, biases, first_bias, self.act)
        return _PopMLPGrad.apply(x, first_bias, self.act, len(weights), *weights, *biases)


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian around `mean(obs)` with a state-independent `log_std` (P, 1, act_dim)."""

    def sample(self, obs: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """Actions (P, B, act_dim) drawn from the Gaussian policy with noise from `gen` (stochastic
        evaluation; shared actors: agent-major rows as in `mean`)."""
        mean = self.mean(obs)
        return mean + self.log_std.exp() * torch.randn(mean.shape, generator=gen)

    def log_prob(self, actions: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        """Gaussian log-density of (P, B, act_dim) actions, summed over the action dims -> (P, B)."""
        return gaussian_log_prob(actions, mean, self.log_std)

    def entropy(self) -> torch.Tensor:
        """(P,) entropy of each member's Gaussian (state-independent)."""
        return _gaussian_entropy(self.log_std)


class Actor(GaussianPolicy):
    """Diagonal Gaussian policies over the normalised action box [-1, 1]^act_dim.

    Independent: P = S x N members, member s*N + i is UAV i of replica s.
    Shared: P = S members, each with a per-agent first-layer bias = the weights of a
    one-hot agent id appended to the observation. log_std is state-independent.
    """

    def __init__(self, seeds: int, n_agents: int, obs_dim: int, hidden: int, layers: int, activation: str,
                 log_std_init: float, shared: bool, act_dim: int = 3, features=None) -> None:
        super().__init__()
        self.seeds, self.n_agents, self.shared, self.obs_dim = seeds, n_agents, shared, obs_dim
        self.pop = seeds if shared else seeds * n_agents
        self.features = features  # tirelay.train.networks.features.ObsFeatures, or None for the raw observation
        in_dim = obs_dim if features is None else features.dim
        self.mlp = PopMLP(self.pop, [in_dim] + [hidden] * layers + [act_dim], activation)
        self.agent_bias = nn.Parameter(torch.zeros(self.pop, n_agents, hidden)) if shared else None
        self.log_std = nn.Parameter(torch.full((self.pop, 1, act_dim), float(log_std_init)))

    def init_replica(self, s: int, gen: torch.Generator) -> None:
        members = [s] if self.shared else range(s * self.n_agents, (s + 1) * self.n_agents)
        for p in members:
            extra = self.agent_bias.data[p] if self.shared else None
            self.mlp.init_member(p, gen, out_gain=0.01, extra_in=extra)

    def mean(self, obs: torch.Tensor, agent: torch.Tensor | None = None) -> torch.Tensor:
        """obs (P, B, obs_dim) -> action means (P, B, act_dim). Shared: `agent` (P, B) long ids,
        or None when B = N x b is laid out agent-major (agent i owns rows i*b .. (i+1)*b)."""
        bias = None
        if self.shared:
            if agent is None:
                P, B, _ = obs.shape
                bias = self.agent_bias[:, :, None, :].expand(P, self.n_agents, B // self.n_agents, -1)
                bias = bias.reshape(P, B, -1)
            else:
                bias = torch.gather(self.agent_bias, 1, agent[..., None].expand(-1, -1, self.agent_bias.shape[2]))
        return self.mlp(obs if self.features is None else self.features.flat(obs), bias)


class Critic(nn.Module):
    """Centralised value functions on the global state: P = S (one per replica) or S x N (per agent).
    Outputs are in ValueNorm's normalised units when value normalisation is on."""

    def __init__(self, seeds: int, per_agent: int, state_dim: int, hidden: int, layers: int,
                 activation: str, features=None) -> None:
        super().__init__()
        self.seeds, self.per_agent = seeds, per_agent
        self.pop = seeds * per_agent
        self.features = features  # tirelay.train.networks.features.StateFeatures, or None for the raw state
        in_dim = state_dim if features is None else features.dim
        self.mlp = PopMLP(self.pop, [in_dim] + [hidden] * layers + [1], activation)

    def init_replica(self, s: int, gen: torch.Generator) -> None:
        for p in range(s * self.per_agent, (s + 1) * self.per_agent):
            self.mlp.init_member(p, gen, out_gain=1.0)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """state (P, B, state_dim) -> values (P, B)."""
        return self.mlp(state if self.features is None else self.features.flat(state))[..., 0]


def clip_grad_norm_per_member(params: list[nn.Parameter], max_norm: float) -> torch.Tensor:
    """Clip the gradient of each population member separately (replicas never share a clip).
    Every param has the population first; returns the (P,) norms before clipping."""
    grads = [p.grad for p in params if p.grad is not None]
    sq = torch.stack([g.reshape(g.shape[0], -1).pow(2).sum(1) for g in grads]).sum(0)
    norm = sq.sqrt()
    scale = (max_norm / (norm + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norm
