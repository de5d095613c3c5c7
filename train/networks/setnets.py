"""Permutation-invariant population networks: one policy for any number of UAVs, GPs and zones.

Each entity type (GPs, other UAVs, zone slots) has its own embedding (one ReLU layer of
hidden/2 units: the per-entity activations of a minibatch are E times an MLP's, and their
memory traffic, not the matmuls, sets the cost), applied to every entity of that type; the embeddings are pooled by a masked mean and a masked max, so the
output cannot depend on the entities' order or count. A context embedding (the UAV's own
state, or the time for the critic) joins the pools, and a head MLP maps them to the
output. Inputs come from `tirelay.train.networks.features` ('rich' entities), which parses the
documented observation layout of whatever env config the network is run on.

Shapes: P population members, B rows, E entities of width w: tokens (P, B, E, w).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from tirelay.config import RelayConfig
from tirelay.train.networks.features import ObsFeatures, StateFeatures
from tirelay.train.networks.nets import GaussianPolicy, PopMLP, hidden_activation

def masked_pools(h: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """(P, B, E, H) embeddings, (P, B, E) mask or None -> (P, B, 2H) mean and max over the masked
    entities (zeros where none is present). Embeddings are ReLU outputs (>= 0), so masking the max
    by multiplication is exact, and max-with-indices keeps the backward pass a cheap scatter."""
    if mask is None:
        return torch.cat([h.mean(2), h.max(2).values], -1)
    m = (mask > 0.5).to(h.dtype)[..., None]
    hm = h * m
    mean = hm.sum(2) / m.sum(2).clamp_min(1.0)
    return torch.cat([mean, hm.max(2).values], -1)


class PopSetNet(nn.Module):
    """P set networks: context (P, B, c) and entity groups {name: (P, B, E, w)} -> (P, B, out)."""

    def __init__(self, pop: int, ctx_width: int, groups: dict[str, int], hidden: int, layers: int, out: int,
                 activation: str) -> None:
        super().__init__()
        self.pop, self.groups = pop, dict(groups)
        self.width = width = max(16, hidden // 2)  # per-entity embedding width (memory-bound: B x E rows)
        self.ctx = PopMLP(pop, [ctx_width, hidden], activation)
        self.embed = nn.ModuleDict({g: PopMLP(pop, [w, width], "relu") for g, w in groups.items()})
        self.head = PopMLP(pop, [hidden + 2 * width * len(groups)] + [hidden] * layers + [out], activation)
        self.act = hidden_activation(activation)

    def init_member(self, p: int, gen: torch.Generator, out_gain: float) -> None:
        self.ctx.init_member(p, gen, out_gain=math.sqrt(2))
        for g in self.groups:
            self.embed[g].init_member(p, gen, out_gain=math.sqrt(2))
        self.head.init_member(p, gen, out_gain=out_gain)

    def forward(self, ctx: torch.Tensor, tokens: dict[str, torch.Tensor],
                masks: dict[str, torch.Tensor | None]) -> torch.Tensor:
        P, B = ctx.shape[:2]
        parts = [self.act(self.ctx(ctx))]
        for g in self.groups:
            x = tokens[g]
            E = x.shape[2]
            if E == 0:
                parts.append(ctx.new_zeros(P, B, 2 * self.width))
                continue
            h = torch.relu(self.embed[g](x.reshape(P, B * E, x.shape[3]))).view(P, B, E, self.width)
            parts.append(masked_pools(h, masks.get(g)))
        return self.head(torch.cat(parts, -1))


class SetActor(GaussianPolicy):
    """A shared Gaussian policy (P = S members, one per replica) over entity sets: the same network
    drives every UAV at any n_uavs, n_ground and obs_nfz (`for_env` re-reads the layout), at the
    altitude_mode and interference it was built for."""

    shared = True

    def __init__(self, seeds: int, env_cfg: RelayConfig, hidden: int, layers: int, activation: str,
                 log_std_init: float) -> None:
        super().__init__()
        self.seeds, self.pop = seeds, seeds
        act_dim = env_cfg.act_dim
        self.for_env(env_cfg)
        w = self.features.widths
        self.net = PopSetNet(seeds, w["own"], {g: w[g] for g in ("gp", "uav", "nfz")},
                             hidden, layers, act_dim, activation)
        self.log_std = nn.Parameter(torch.full((seeds, 1, act_dim), float(log_std_init)))

    def for_env(self, env_cfg: RelayConfig) -> "SetActor":
        """Read observations of `env_cfg`'s layout from now on (no parameter changes)."""
        features = ObsFeatures("rich", env_cfg)
        if hasattr(self, "features") and features.widths != self.features.widths:
            built = self.features.cfg
            raise ValueError(f"this set actor was built for altitude_mode={built.altitude_mode!r}, "
                             f"interference={built.interference!r}; the env has altitude_mode="
                             f"{env_cfg.altitude_mode!r}, interference={env_cfg.interference!r}: its inputs differ")
        self.features = features
        self.n_agents, self.obs_dim = env_cfg.n_uavs, env_cfg.obs_dim
        return self

    def init_replica(self, s: int, gen: torch.Generator) -> None:
        self.net.init_member(s, gen, out_gain=0.01)

    def mean(self, obs: torch.Tensor, agent: torch.Tensor | None = None) -> torch.Tensor:
        """obs (P, B, obs_dim) -> (P, B, act_dim); the agent id is not an input (UAVs are interchangeable)."""
        e = self.features.entities(obs)
        return self.net(e["own"], {"gp": e["gp"], "uav": e["uav"], "nfz": e["nfz"]},
                        {"uav": e["uav_mask"], "nfz": e["nfz_mask"]})


class SetCritic(nn.Module):
    """Centralised values over the state's entities (UAVs, GPs, zones): P = S x per_agent members."""

    def __init__(self, seeds: int, per_agent: int, env_cfg: RelayConfig, hidden: int, layers: int,
                 activation: str) -> None:
        super().__init__()
        self.seeds, self.per_agent, self.pop = seeds, per_agent, seeds * per_agent
        self.features = StateFeatures("rich", env_cfg)
        w = self.features.widths
        self.net = PopSetNet(self.pop, w["ctx"], {g: w[g] for g in ("uav", "gp", "nfz")}, hidden, layers, 1, activation)

    def init_replica(self, s: int, gen: torch.Generator) -> None:
        for p in range(s * self.per_agent, (s + 1) * self.per_agent):
            self.net.init_member(p, gen, out_gain=1.0)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        e = self.features.entities(state)
        return self.net(e["ctx"], {"uav": e["uav"], "gp": e["gp"], "nfz": e["nfz"]},
                        {"uav": e["uav_mask"], "nfz": e["nfz_mask"]})[..., 0]
