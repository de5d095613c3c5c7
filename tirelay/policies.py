"""Built-in policies: the floor any learner must beat.

A policy is called with an env (`RelayEnv` or `ReferenceEnv`: both expose the state views
`uav_pos`, `uav_alt`, `gp_pos`, `nfz`, `nfz_count`, `alive`, `t`) and returns a `(W, N, A)`
float32 action batch in the paper's units (A = config.act_dim: a_z joins with altitude control). The heuristic reads the true world state (it is a
centralised engineer's baseline, not a decentralised policy).
"""

from __future__ import annotations

import math

import torch

from tirelay.config import RelayConfig
from tirelay.spec import FSPL_KM_GHZ_DB
from tirelay.types import ALL_POLICIES


class RandomPolicy:
    """Uniform actions over the whole action box."""

    def __init__(self, config: RelayConfig, seed: int = 0) -> None:
        self.low = torch.tensor(config.action_low, dtype=torch.float32)
        self.high = torch.tensor(config.action_high, dtype=torch.float32)
        self.gen = torch.Generator().manual_seed(seed)

    def __call__(self, env) -> torch.Tensor:
        u = torch.rand((env.num_worlds, env.config.n_uavs, env.config.act_dim), generator=self.gen)
        return self.low + u * (self.high - self.low)


class HoverPolicy:
    """Stay where spawned (and at the start altitude), transmitting at a fixed moderate power."""

    def __init__(self, config: RelayConfig, seed: int = 0, power_dbm: float = 35.0) -> None:
        self.power_dbm = min(max(power_dbm, config.power_min_dbm), config.power_max_dbm)

    def __call__(self, env) -> torch.Tensor:
        a = torch.zeros((env.num_worlds, env.config.n_uavs, env.config.act_dim))
        a[..., 2] = self.power_dbm
        return a


class HeuristicPolicy:
    """What a relay engineer would write by hand.

    - Placement: one k-means step over the GPs, seeded with the UAVs' own positions, so
      each UAV serves the GPs nearest to it; a UAV that serves none moves to the middle of
      the others, as a relay. Targets are pulled toward the swarm's centre by `cohesion`
      so UAV-UAV links hold.
    - Motion: straight to the target at full speed; near it, a small orbit (a step just
      over `hover_eps`) avoids the hover penalty for almost no energy.
    - NFZs: a planned position inside a zone (plus a margin) is pushed out to its rim.
    - Power: the link budget for the hardest served GP link (or nearest UAV neighbour)
      plus a fading margin, so nearby clusters cost little energy; capped at what the
      battery can sustain until the episode's end. With channel="a2g" a link's budget is
      its mean loss: free space plus the LoS-weighted excess loss (docs/model.md §13).
    - Altitude (altitude_mode="action"): of `alt_levels` altitudes in [alt_min, alt_max],
      the one whose hardest served link has the smallest mean loss, at full climb rate.
    - Interference (interference="cochannel", docs/model.md §14; `interference_aware`): a
      UAV's power also drowns its co-channel neighbours' links, so the powers are chosen
      together: starting from the link budgets, each UAV in turn takes the power of a
      `power_step_db` grid that maximises what power changes in the reward, w_comm R_comm +
      w_uav R_uav - w_energy P_energy, predicted at the links' mean losses with the SINR of
      §14 (the others' powers held), for `power_rounds` passes (best response).
    """

    def __init__(self, config: RelayConfig, seed: int = 0, cohesion: float = 0.15,
                 margin_db: float = 6.0, nfz_margin: float = 0.01, kmeans_iters: int = 3,
                 alt_levels: int = 19, interference_aware: bool = True, power_step_db: float = 2.0,
                 power_rounds: int = 2) -> None:
        self.c = config
        self.cohesion = cohesion
        self.margin_db = margin_db
        self.nfz_margin = nfz_margin
        self.kmeans_iters = kmeans_iters
        self.alt_levels = alt_levels
        self.interference_aware = interference_aware and config.cochannel
        self.power_rounds = power_rounds
        self.power_levels = torch.arange(config.power_min_dbm, config.power_max_dbm + 1e-6, power_step_db)

    def _fspl_db(self, d_m: torch.Tensor) -> torch.Tensor:
        return 20 * torch.log10(d_m.clamp_min(1.0) / 1000) + 20 * math.log10(self.c.freq_ghz) + FSPL_KM_GHZ_DB

    def _ground_loss_db(self, h_m: torch.Tensor, alt_m: torch.Tensor) -> torch.Tensor:
        """Mean air-ground loss (dB) at horizontal distance h_m and altitude alt_m."""
        c = self.c
        loss = self._fspl_db(torch.sqrt(h_m**2 + alt_m**2))
        if c.channel == "a2g":
            a = c.a2g
            theta = torch.rad2deg(torch.atan2(alt_m, h_m.clamp_min(1.0)))
            p_los = 1.0 / (1.0 + a["los_a"] * torch.exp(-a["los_b"] * (theta - a["los_a"])))
            loss = loss + p_los * a["eta_los_db"] + (1.0 - p_los) * a["eta_nlos_db"]
        return loss

    def _budget_power(self, loss_db: torch.Tensor) -> torch.Tensor:
        """Power (dBm) that puts a link of mean loss loss_db at rssi_th + margin."""
        c = self.c
        p = c.rssi_th_dbm + self.margin_db + loss_db - c.g_ant_db
        return p.clamp(c.power_min_dbm, c.power_max_dbm)

    def _best_altitude(self, q: torch.Tensor, gp: torch.Tensor, served: torch.Tensor, alt: torch.Tensor) -> torch.Tensor:
        """(W, N) the level whose hardest link from q to the served GPs has the least mean loss;
        the current altitude for a UAV that serves none."""
        c = self.c
        levels = torch.linspace(c.alt_min_m, c.alt_max_m, self.alt_levels)  # (L,)
        h = (torch.cdist(q, gp) * c.area_m)[..., None]  # (W, N, M, 1)
        loss = self._ground_loss_db(h, levels)  # (W, N, M, L) by broadcasting
        worst = torch.where(served[..., None], loss, torch.full_like(loss, -1e9)).amax(2)  # (W, N, L)
        best = levels[worst.argmin(-1)]
        return torch.where(served.any(2), best, alt)

    def _predicted_reward(self, power: torch.Tensor, loss_ug: torch.Tensor, loss_uu: torch.Tensor,
                          pair_scored: torch.Tensor, alive: torch.Tensor, co: torch.Tensor) -> torch.Tensor:
        """The reward terms power changes, w_comm R_comm + w_uav R_uav - w_energy P_energy's
        transmit part, at mean losses: power (..., N) dBm; loss_ug (..., N, M) and loss_uu
        (..., N, N) in dB; pair_scored (..., N, N) the live pairs R_uav scores by their probability
        (neither too close nor too far); alive (..., N); co (..., N, N) [u, v]: v interferes with
        u's links (live, v != u, same channel). -> (...)."""
        c = self.c
        rx_ug = power[..., :, None] + c.g_ant_db - loss_ug  # (..., N, M) dBm
        rx_uu = power[..., :, None] + c.g_ant_db - loss_uu  # (..., N, N) [tx, rx]
        eye = torch.eye(power.shape[-1], dtype=torch.bool)
        noise_mw = 10.0 ** (c.noise_dbm / 10.0)
        i_ug = co.to(rx_ug.dtype) @ 10.0 ** (rx_ug / 10.0)  # [u, g]: sum of R_vg over u's interferers v
        i_uu = co.to(rx_uu.dtype) @ torch.where(eye, 0.0, 10.0 ** (rx_uu / 10.0))  # a receiver is no interferer

        def prob(rx, interference):
            sensitivity = torch.sigmoid((rx - c.rssi_th_dbm) / c.rssi_scale_db)
            sinr = rx - 10.0 * torch.log10(noise_mw + interference)
            return sensitivity * torch.sigmoid((sinr - c.sinr_th_db) / c.sinr_scale_db)

        p_ug = torch.where(alive[..., :, None], prob(rx_ug, i_ug), 0.0)
        p_uu = prob(rx_uu, i_uu)
        p_pair = torch.minimum(p_uu, p_uu.transpose(-1, -2))
        pairs = (alive[..., :, None] & alive[..., None, :] & ~eye).sum((-1, -2)).clamp_min(1)
        r_uav = torch.where(pair_scored, p_pair, 0.0).sum((-1, -2)) / pairs  # the part power moves
        watts = torch.where(alive, 10.0 ** (power / 10.0) / 1000.0, 0.0).sum(-1)
        energy = c.k_comm_mah_per_w * watts / (c.n_uavs * c.energy_budget_mah)
        return c.w_comm * p_ug.amax(-2).mean(-1) + c.w_uav * r_uav - c.w_energy * energy

    def _cochannel_power(self, power: torch.Tensor, cap: torch.Tensor, q: torch.Tensor, alt: torch.Tensor,
                         gp: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
        """(W, N) powers by best response on `_predicted_reward` (class docstring), from `power`
        (the link budgets), each at most `cap`; at the planned positions q (W, N, 2) and altitudes
        alt (W, N)."""
        c = self.c
        W, N = power.shape
        loss_ug = self._ground_loss_db(torch.cdist(q, gp) * c.area_m, alt[..., None])  # (W, N, M)
        d_uu = torch.sqrt((torch.cdist(q, q) * c.area_m) ** 2 + (alt[:, :, None] - alt[:, None, :]) ** 2)
        loss_uu = self._fspl_db(d_uu)
        live_pair = alive[:, :, None] & alive[:, None, :] & ~torch.eye(N, dtype=torch.bool)
        pair_scored = live_pair & (d_uu >= c.d_safe_uu_m) & (d_uu <= c.d_max_uu_m)
        channel = torch.arange(N) % c.n_channels
        co = live_pair & (channel[:, None] == channel[None, :])[None]  # [w, u, v]: v interferes with u
        G = len(self.power_levels)
        # (W, G, ...) copies: candidate g of UAV u in row g
        loss_ug, loss_uu, pair_scored, co = (x[:, None].expand(W, G, *x.shape[1:]) for x in (loss_ug, loss_uu,
                                                                                           pair_scored, co))
        alive_g = alive[:, None].expand(W, G, N)
        power = torch.minimum(power, cap)
        for _ in range(self.power_rounds):
            for u in range(N):
                trial = power[:, None, :].repeat(1, G, 1)  # (W, G, N)
                trial[..., u] = torch.minimum(self.power_levels[None, :], cap[:, u:u + 1])
                score = self._predicted_reward(trial, loss_ug, loss_uu, pair_scored, alive_g, co)  # (W, G)
                best = score.argmax(1)  # the lowest power among equal scores
                power = power.clone()
                power[:, u] = trial[torch.arange(W), best, u]
        return power

    def __call__(self, env, shift: torch.Tensor | None = None) -> torch.Tensor:
        """(W, N, A) actions; `shift` (W, N, A), a residual learner's correction of the plan in
        env units: target position (map units), power (dB) and altitude (m) offsets."""
        c = self.c
        uav = env.uav_pos.detach().to("cpu", torch.float32)  # (W, N, 2)
        gp = env.gp_pos.detach().to("cpu", torch.float32)  # (W, M, 2)
        alive = env.alive.detach().to("cpu")  # (W, N)
        W, N, _ = uav.shape
        big = torch.tensor(1e6)

        # k-means over GPs, centroids seeded by (live) UAV positions
        cent = uav.clone()
        for _ in range(self.kmeans_iters):
            d = torch.cdist(gp, cent)  # (W, M, N)
            d = torch.where(alive[:, None, :], d, big)
            assign = d.argmin(dim=2)  # (W, M)
            onehot = torch.nn.functional.one_hot(assign, N).float()  # (W, M, N)
            count = onehot.sum(1)  # (W, N)
            served = torch.einsum("wmn,wmd->wnd", onehot, gp) / count.clamp_min(1)[..., None]
            live_f = alive.float()[..., None]
            centre = (served * (count[..., None] > 0) * live_f).sum(1) / ((count > 0) & alive).float().sum(1).clamp_min(1)[..., None]
            cent = torch.where(count[..., None] > 0, served, centre[:, None, :])
        swarm_centre = (cent * alive.float()[..., None]).sum(1, keepdim=True) / alive.float().sum(1).clamp_min(1)[:, None, None]
        target = cent + self.cohesion * (swarm_centre - cent)
        if shift is not None:
            target = (target + shift[..., :2]).clamp(0.0, 1.0)

        # step toward the target; orbit when there
        scale = c.uav_speed_scale
        delta = target - uav
        max_step = c.move_max * scale
        dist = delta.norm(dim=2, keepdim=True)
        step = delta * torch.clamp(max_step / dist.clamp_min(1e-9), max=1.0)
        orbit_r = 1.2 * c.hover_eps
        t = env.t.detach().to("cpu").float()[:, None]
        angle = 2.0 * t + torch.arange(N, dtype=torch.float32)[None, :]
        orbit = torch.stack([torch.cos(angle), torch.sin(angle)], dim=2) * orbit_r
        step = torch.where(dist < 2 * orbit_r, orbit, step)
        q = (uav + step).clamp(0.0, 1.0)

        # keep out of NFZs: push the planned position onto the zone's rim (+ margin)
        nfz = env.nfz.detach().to("cpu", torch.float32)  # (W, K, 3)
        K = nfz.shape[1]
        if K:
            present = torch.arange(K)[None, :] < env.nfz_count.detach().to("cpu")[:, None]  # (W, K)
            for _ in range(2):
                rel = q[:, :, None, :] - nfz[:, None, :, :2]  # (W, N, K, 2)
                r = nfz[:, None, :, 2] + self.nfz_margin
                d = rel.norm(dim=3).clamp_min(1e-9)
                inside = (d < r) & present[:, None, :]
                push = rel / d[..., None] * (r - d)[..., None] * inside[..., None]
                q = (q + push.sum(2)).clamp(0.0, 1.0)
        move = ((q - uav) / scale).clamp(-c.move_max, c.move_max)

        # altitude: toward the level that serves this UAV's GPs best
        served_mask = torch.nn.functional.one_hot(torch.where(alive[:, None, :], torch.cdist(gp, uav), big).argmin(2), N).transpose(1, 2).bool()
        alt = env.uav_alt.detach().to("cpu", torch.float32) if c.altitude_control else torch.full((W, N), c.uav_altitude_m)
        climb_m = torch.zeros(W, N)
        if c.altitude_control:
            goal = self._best_altitude(q, gp, served_mask, alt)
            if shift is not None:
                goal = goal + shift[..., 3]
            climb = ((goal - alt) / c.climb_max_m).clamp(-1.0, 1.0)
            climb_m = climb * c.climb_max_m
            alt = (alt + climb_m).clamp(c.alt_min_m, c.alt_max_m)

        # power from the link budget of the hardest link this UAV must hold
        gp_h = torch.cdist(uav, gp) * c.area_m  # (W, N, M)
        uu = torch.cdist(uav, uav) * c.area_m
        uu = torch.where(torch.eye(N, dtype=torch.bool)[None] | ~alive[:, None, :], big, uu)
        near_uav = uu.amin(2) if N > 1 else torch.zeros(W, N)
        near_uav = torch.where(near_uav < big, near_uav, torch.zeros_like(near_uav))
        if c.channel == "fspl" and not c.altitude_control:  # the farther of the two links is the harder one
            far_gp = torch.where(served_mask, torch.sqrt(gp_h**2 + c.uav_altitude_m**2), torch.zeros_like(gp_h)).amax(2)
            power = self._budget_power(self._fspl_db(torch.maximum(far_gp, near_uav)))
        else:
            gp_loss = torch.where(served_mask, self._ground_loss_db(gp_h, alt[..., None]), torch.full_like(gp_h, -1e9)).amax(2)
            power = self._budget_power(torch.maximum(gp_loss, self._fspl_db(near_uav)))
        # never spend faster than the battery can sustain until the episode ends
        steps_left = (c.max_steps - env.t.detach().to("cpu").float()).clamp_min(1.0)[:, None]
        moved_m = (q - uav).norm(dim=2) * c.area_m
        spare = (env.battery_mah.detach().to("cpu") / steps_left - c.e_hover_mah - c.k_move_mah_per_m * moved_m
                 - c.k_climb_mah_per_m * climb_m.clamp_min(0.0))
        sustainable = 10 * torch.log10(spare.clamp_min(1e-6) * 1000 / max(c.k_comm_mah_per_w, 1e-9))
        if self.interference_aware:
            power = self._cochannel_power(power, sustainable, q, alt, gp, alive)
        if shift is not None:
            power = power + shift[..., 2]
        power = torch.minimum(power, sustainable).clamp(c.power_min_dbm, c.power_max_dbm)
        parts = [move, power[..., None]] + ([climb[..., None]] if c.altitude_control else [])
        return torch.cat(parts, dim=2)


def make_policy(name: str, config: RelayConfig, seed: int = 0, **kwargs):
    if name == "random":
        return RandomPolicy(config, seed)
    if name == "hover":
        return HoverPolicy(config, seed, **kwargs)
    if name == "heuristic":
        return HeuristicPolicy(config, seed, **kwargs)
    if name == "planner":
        from tirelay.planner import PlannerPolicy

        return PlannerPolicy(config, seed, **kwargs)
    raise ValueError(f"unknown policy {name!r}; choose one of {ALL_POLICIES}")
