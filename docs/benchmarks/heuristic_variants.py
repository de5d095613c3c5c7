"""How far the built-in heuristic's own family goes (docs/strong-recipe.md, "The heuristic's family").

Evaluates HeuristicPolicy over a grid of its cohesion and power margin, and a variant that
also pulls UAV pairs lying just beyond d_max_uu (where R_uav scores -0.5) to just inside it,
on the same 1000 evaluation worlds as `tirelay eval --policy heuristic --episodes 1000`.

    python docs/benchmarks/heuristic_variants.py
"""

from __future__ import annotations

import itertools

import torch

from tirelay import RelayConfig
from tirelay.policies import HeuristicPolicy
from tirelay.train.evaluate import evaluate


class PairSnap(HeuristicPolicy):
    """The heuristic, then each live pair whose planned positions lie between `inside` and
    d_max_uu + `slack` (map units) moves toward each other to `inside` apart."""

    def __init__(self, config: RelayConfig, slack: float, inside: float = 0.385, **kwargs) -> None:
        super().__init__(config, **kwargs)
        self.slack, self.inside = slack, inside

    def __call__(self, env) -> torch.Tensor:
        a = super().__call__(env).clone()
        c = self.c
        uav, alive = env.uav_pos.detach().float(), env.alive
        q = uav + a[..., :2] * c.uav_speed_scale
        shift = torch.zeros_like(q)
        for i, j in itertools.permutations(range(c.n_uavs), 2):
            d = (q[:, j] - q[:, i]).norm(dim=-1)
            near = (d > self.inside) & (d < c.d_max_uu_m / c.area_m + self.slack) & alive[:, i] & alive[:, j]
            toward = (q[:, j] - q[:, i]) / d.clamp_min(1e-9)[:, None]
            shift[:, i] += torch.where(near[:, None], toward * ((d - self.inside) / 2)[:, None], 0.0)
        a[..., :2] = (((q + shift).clamp(0, 1) - uav) / c.uav_speed_scale).clamp(-c.move_max, c.move_max)
        return a


def row(name: str, make) -> None:
    s = evaluate(RelayConfig(), make, 1000).summary()
    terms = " ".join(f"{k} {s[k]['mean']:.3f}" for k in ("r_dist", "r_comm", "p_energy", "r_uav"))
    print(f"| {name} | {s['return']['mean']:.1f} ± {s['return']['ci95']:.1f} | {terms} |", flush=True)


if __name__ == "__main__":
    cfg = RelayConfig()
    for cohesion, margin in itertools.product([0.0, 0.15, 0.3, 0.45], [0.0, 3.0, 6.0]):
        row(f"cohesion {cohesion}, margin {margin:g} dB",
            lambda s, c=cohesion, m=margin: HeuristicPolicy(cfg, cohesion=c, margin_db=m))
    for cohesion, slack, margin in itertools.product([0.0, 0.15], [0.05, 0.1, 0.2], [3.0, 6.0]):
        row(f"pair snap {slack}, cohesion {cohesion}, margin {margin:g} dB",
            lambda s, c=cohesion, k=slack, m=margin: PairSnap(cfg, k, cohesion=c, margin_db=m))
