"""What the networks read: the flat observation/state as is ('raw'), or as entities with derived
features ('rich'), computed in torch from the documented layout (`tirelay.spec`).

The derived features use nothing but the UAV's own observation (or, for the critic, the
global state), so decentralised execution is kept; they only spare the networks from
learning geometry an engineer writes in one line: distances, which GP this UAV is the
nearest live UAV to, the power a link of that length needs (free-space budget + 6 dB
margin, normalised to the power range), the edge distance of each zone and, with
interference="cochannel", the SINR a link would have at the UAVs' last powers.

Entities (leading dims `...` are anything, e.g. (P, B)):
    own  (..., 12 + a + c)      position, battery, last power, (altitude), (channel), time; centroid
                                (dx, dy) of the GPs this UAV is nearest to, their share, its distance,
                                the power the farthest of them needs; the swarm's centre (dx, dy; self
                                included)
    gp   (..., M, 6 + c)        dx, dy, covered, distance, nearest flag, power needed, (SINR margin)
    uav  (..., N-1, 5 + a + 2c) dx, dy, alive, distance, power needed, (relative altitude),
                                (last power, same-channel flag)                   mask: alive
    nfz  (..., Z, 6)            dx, dy, radius, present, edge distance, inside    mask: present
a = 1 with altitude_mode="action" (the altitude segments of the layout), c = 1 with
interference="cochannel" (the channel segments, docs/model.md §14), else 0; distances are
horizontal, the powers needed use the UAVs' altitudes. The SINR margin of own link to a GP is
(SINR - sinr_th_db) / SINR_SCALE_DB at free-space losses, own last power against the live
same-channel UAVs' last powers (no fading: what the link gets on average, in dB terms).
`widths` holds each entity's width.
"""

from __future__ import annotations

import math

import torch

from tirelay.config import RelayConfig
from tirelay.spec import FSPL_KM_GHZ_DB
from tirelay.spec import obs_segments, state_segments

from tirelay.train.config import FEATURES
GP_WIDTH, UAV_WIDTH, NFZ_WIDTH, OWN_WIDTH = 6, 5, 6, 12
FAR = 2.0  # stands for "no other live UAV" in distances (map units; the map's diagonal is 1.41)
LINK_MARGIN_DB = 6.0
SINR_SCALE_DB = 20.0  # the SINR margin features: (SINR - sinr_th_db) / 20 dB, clipped to [-1.5, 1.5]


class Geometry:
    """Link-budget helpers from the env config."""

    def __init__(self, cfg: RelayConfig) -> None:
        self.area_m, self.alt_m = cfg.area_m, cfg.uav_altitude_m
        self.alt_lo, self.alt_span = cfg.alt_min_m, cfg.alt_max_m - cfg.alt_min_m
        self.fspl0 = 20 * math.log10(cfg.freq_ghz) + FSPL_KM_GHZ_DB - 60.0  # FSPL = 20 log10(d_m) + fspl0
        self.need0 = cfg.rssi_th_dbm + LINK_MARGIN_DB - cfg.g_ant_db
        self.p_lo, self.p_span = cfg.power_min_dbm, cfg.power_max_dbm - cfg.power_min_dbm
        self.g_ant, self.noise_mw, self.sinr_th = cfg.g_ant_db, 10.0 ** (cfg.noise_dbm / 10.0), cfg.sinr_th_db

    @staticmethod
    def _metres(d: torch.Tensor, area_m: float, vertical_m) -> torch.Tensor:
        d_m = d * area_m
        return d_m if vertical_m is None else torch.sqrt(d_m * d_m + vertical_m ** 2)

    def power_needed(self, d: torch.Tensor, vertical_m: float | torch.Tensor | None) -> torch.Tensor:
        """Normalised power (0 = power_min, 1 = power_max; may exceed) for a link of d map units
        horizontally and `vertical_m` metres vertically (None: a level link)."""
        d_m = self._metres(d, self.area_m, vertical_m)
        p = self.need0 + 20 * torch.log10(d_m.clamp_min(1.0)) + self.fspl0
        return ((p - self.p_lo) / self.p_span).clamp(-0.5, 1.5)

    def received_dbm(self, power: torch.Tensor, d: torch.Tensor, vertical_m) -> torch.Tensor:
        """Mean received power (dBm; free space, no fading) of a transmitter at normalised power
        `power` over d map units horizontally and `vertical_m` metres vertically."""
        d_m = self._metres(d, self.area_m, vertical_m)
        return self.p_lo + power * self.p_span + self.g_ant - 20 * torch.log10(d_m.clamp_min(1.0)) - self.fspl0

    def sinr_margin(self, signal_dbm: torch.Tensor, interferers_dbm: torch.Tensor,
                    interferes: torch.Tensor) -> torch.Tensor:
        """(SINR - sinr_th_db) / SINR_SCALE_DB, clipped to [-1.5, 1.5], of links received at
        `signal_dbm` (...) under interferers received at `interferers_dbm` (..., K) where
        `interferes` (..., K) is True."""
        i_mw = torch.where(interferes, 10.0 ** (interferers_dbm / 10.0), torch.zeros_like(interferers_dbm)).sum(-1)
        sinr = signal_dbm - 10.0 * torch.log10(self.noise_mw + i_mw)
        return ((sinr - self.sinr_th) / SINR_SCALE_DB).clamp(-1.5, 1.5)

    def altitude_m(self, normalised: torch.Tensor) -> torch.Tensor:
        """The layout's (h - alt_min) / (alt_max - alt_min) -> h in metres."""
        return self.alt_lo + normalised * self.alt_span


class _Features:
    """Shared set-up: the kind, the env config, its segment layout and link-budget helpers."""

    def __init__(self, kind: str, cfg: RelayConfig, segments) -> None:
        if kind not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES}, got {kind!r}")
        self.kind, self.cfg = kind, cfg
        self.seg = segments(cfg)
        self.geo = Geometry(cfg)
        self.alt = int(cfg.altitude_control)  # extra columns that carry altitude
        self.chan = int(cfg.cochannel)  # extra columns that carry channels and powers (docs/model.md §14)


class ObsFeatures(_Features):
    """Actor inputs of one env config: `flat(obs)` for MLPs, `entities(obs)` for set encoders."""

    def __init__(self, kind: str, cfg: RelayConfig) -> None:
        super().__init__(kind, cfg, obs_segments)
        n, m, z = cfg.n_uavs, cfg.n_ground, cfg.obs_nfz
        a, c = self.alt, self.chan
        self.widths = {"own": OWN_WIDTH + a + c, "gp": GP_WIDTH + c, "uav": UAV_WIDTH + a + 2 * c, "nfz": NFZ_WIDTH}
        w = self.widths
        self.dim = cfg.obs_dim if kind == "raw" else w["own"] + m * w["gp"] + (n - 1) * w["uav"] + z * w["nfz"]

    def entities(self, obs: torch.Tensor) -> dict[str, torch.Tensor]:
        s, lead = self.seg, obs.shape[:-1]
        own = obs[..., :s["time"].stop]  # own_pos, own_battery, own_power, own_alt, own_channel, time
        gp_rel = obs[..., s["gp_rel"].slice].reshape(*lead, -1, 2)
        covered = obs[..., s["gp_covered"].slice]
        uav_rel = obs[..., s["uav_rel"].slice].reshape(*lead, -1, 2)
        alive = obs[..., s["uav_alive"].slice]
        zones = obs[..., s["nfz"].slice].reshape(*lead, -1, 4)

        d_gp = gp_rel.norm(dim=-1)  # (..., M)
        # other UAV k's distance to GP j: |(g_j - p_i) - (p_k - p_i)|
        d_others = (gp_rel[..., :, None, :] - uav_rel[..., None, :, :]).norm(dim=-1)  # (..., M, N-1)
        if uav_rel.shape[-2]:  # dead ones far away
            d_other = torch.where(alive[..., None, :] > 0.5, d_others, torch.full_like(d_others, FAR)).amin(-1)
        else:
            d_other = torch.full_like(d_gp, FAR)
        nearest = (d_gp <= d_other).to(obs.dtype)
        height, dz, rel_alt = self.geo.alt_m, None, []
        if self.alt:
            height = self.geo.altitude_m(obs[..., s["own_alt"].slice])  # (..., 1)
            dz = obs[..., s["uav_rel_alt"].slice] * self.geo.alt_span
            rel_alt = [obs[..., s["uav_rel_alt"].slice, None]]
        need_gp = self.geo.power_needed(d_gp, height)
        gp_cols = [gp_rel, covered[..., None], d_gp[..., None], nearest[..., None], need_gp[..., None]]
        d_uav = uav_rel.norm(dim=-1)
        uav_cols = [uav_rel, alive[..., None], d_uav[..., None], self.geo.power_needed(d_uav, dz)[..., None], *rel_alt]
        if self.chan:  # docs/model.md §14: the others' powers and channels, and what they do to own links
            power = obs[..., s["uav_power"].slice]  # (..., N-1)
            same = obs[..., s["uav_same_channel"].slice]
            heights = height + dz if self.alt else height  # the other UAVs' altitudes
            signal = self.geo.received_dbm(obs[..., s["own_power"].slice], d_gp, height)  # (..., M)
            others = self.geo.received_dbm(power[..., None, :], d_others,
                                           heights[..., None, :] if self.alt else heights)  # (..., M, N-1)
            interferes = ((alive > 0.5) & (same > 0.5))[..., None, :].expand(others.shape)
            gp_cols.append(self.geo.sinr_margin(signal, others, interferes)[..., None])
            uav_cols += [power[..., None], same[..., None]]
        gp = torch.cat(gp_cols, -1)
        uav = torch.cat(uav_cols, -1)
        # the GPs this UAV is the nearest live UAV to (one k-means assignment step): their centroid,
        # share and the power the farthest of them needs; and the swarm's centre
        served = nearest.sum(-1, keepdim=True)
        centroid = (gp_rel * nearest[..., None]).sum(-2) / served.clamp_min(1.0)
        far_need = (need_gp * nearest).amax(-1, keepdim=True)
        swarm = (uav_rel * alive[..., None]).sum(-2) / (1.0 + alive.sum(-1, keepdim=True))
        own = torch.cat([own, centroid, served / max(1, gp_rel.shape[-2]), centroid.norm(dim=-1, keepdim=True),
                         far_need, swarm], -1)
        present = zones[..., 3]
        edge = (zones[..., :2].norm(dim=-1) - zones[..., 2]) * present
        nfz = torch.cat([zones, edge[..., None], ((edge < 0) & (present > 0.5)).to(obs.dtype)[..., None]], -1)
        return {"own": own, "gp": gp, "uav": uav, "uav_mask": alive, "nfz": nfz, "nfz_mask": present}

    def flat(self, obs: torch.Tensor) -> torch.Tensor:
        """(..., obs_dim) -> (..., dim)."""
        if self.kind == "raw":
            return obs
        e = self.entities(obs)
        lead = obs.shape[:-1]
        return torch.cat([e["own"], e["gp"].reshape(*lead, -1), e["uav"].reshape(*lead, -1),
                          e["nfz"].reshape(*lead, -1)], -1)


class StateFeatures(_Features):
    """Critic inputs: the raw state, plus ('rich') each GP's distance to its nearest live UAV and
    the power that link needs, each UAV pair's distance, each UAV's distance to the nearest
    zone edge (negative inside) and, with interference="cochannel", each GP's SINR margin from
    its nearest live UAV (as the actor's, against that UAV's live co-channel neighbours)."""

    def __init__(self, kind: str, cfg: RelayConfig) -> None:
        super().__init__(kind, cfg, state_segments)
        n, m = cfg.n_uavs, cfg.n_ground
        self.iu = torch.triu_indices(n, n, 1)
        self.dim = cfg.state_dim + (0 if kind == "raw" else (2 + self.chan) * m + self.iu.shape[1] + n)
        self.widths = {"ctx": 1, "uav": 6 + self.alt + 2 * self.chan, "gp": 5 + self.chan, "nfz": 4}

    def entities(self, state: torch.Tensor) -> dict[str, torch.Tensor]:
        """Tokens for a set critic: uav (..., N, 6 + a + 2c) position, battery, alive, distance to
        the nearest other live UAV, nearest zone edge, (altitude), (last power, channel); gp
        (..., M, 5 + c) position, covered, distance to the nearest live UAV, power needed, (SINR
        margin of that link); nfz (..., K, 4) with mask nfz_mask; ctx (..., 1) time."""
        s, lead = self.seg, state.shape[:-1]
        uav = state[..., s["uav_pos"].slice].reshape(*lead, -1, 2)
        gp = state[..., s["gp_pos"].slice].reshape(*lead, -1, 2)
        zones = state[..., s["nfz"].slice].reshape(*lead, -1, 3)
        alive = state[..., s["alive"].slice]
        present = state[..., s["nfz_present"].slice]
        (d_near, need), edge = self._gp_link(state, gp, uav, alive > 0.5), self._zone_edge(uav, zones, present > 0.5)
        uu = (uav[..., :, None, :] - uav[..., None, :, :]).norm(dim=-1)
        eye = torch.eye(uu.shape[-1], dtype=torch.bool)
        uu = torch.where(eye | (alive[..., None, :] < 0.5), torch.full_like(uu, FAR), uu).amin(-1)
        battery = state[..., s["battery"].slice]
        uav_cols = [uav, battery[..., None], alive[..., None], uu[..., None], edge[..., None]]
        if self.alt:
            uav_cols.append(state[..., s["uav_alt"].slice][..., None])
        gp_cols = [gp, state[..., s["gp_covered"].slice][..., None], d_near[..., None], need[..., None]]
        if self.chan:
            uav_cols += [state[..., s["uav_power"].slice][..., None], state[..., s["uav_channel"].slice][..., None]]
            gp_cols.append(self._gp_sinr(state, gp, uav, alive > 0.5)[..., None])
        return {"ctx": state[..., s["time"].slice],
                "uav": torch.cat(uav_cols, -1),
                "uav_mask": alive,
                "gp": torch.cat(gp_cols, -1),
                "nfz": torch.cat([zones, present[..., None]], -1), "nfz_mask": present}

    @staticmethod
    def _gp_nearest(gp: torch.Tensor, uav: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
        d = (gp[..., :, None, :] - uav[..., None, :, :]).norm(dim=-1)  # (..., M, N)
        return torch.where(alive[..., None, :], d, torch.full_like(d, FAR)).amin(-1)

    def _gp_link(self, state: torch.Tensor, gp: torch.Tensor, uav: torch.Tensor,
                 alive: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each GP's horizontal distance to its nearest live UAV and the power that link needs
        (at that UAV's altitude), both (..., M)."""
        if not self.alt:
            d_near = self._gp_nearest(gp, uav, alive)
            return d_near, self.geo.power_needed(d_near, self.geo.alt_m)
        d = (gp[..., :, None, :] - uav[..., None, :, :]).norm(dim=-1)  # (..., M, N)
        d_near, k = torch.where(alive[..., None, :], d, torch.full_like(d, FAR)).min(-1)
        alt = state[..., self.seg["uav_alt"].slice]
        height = self.geo.altitude_m(alt[..., None, :].expand(d.shape).gather(-1, k[..., None])[..., 0])
        return d_near, self.geo.power_needed(d_near, height)

    def _gp_sinr(self, state: torch.Tensor, gp: torch.Tensor, uav: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
        """(..., M) the SINR margin (Geometry.sinr_margin) of each GP's link from its nearest live
        UAV, at the UAVs' last powers, against the other live UAVs on that UAV's channel."""
        d = (gp[..., :, None, :] - uav[..., None, :, :]).norm(dim=-1)  # (..., M, N)
        k = torch.where(alive[..., None, :], d, torch.full_like(d, FAR)).argmin(-1, keepdim=True)  # (..., M, 1)
        heights = self.geo.alt_m
        if self.alt:
            heights = self.geo.altitude_m(state[..., self.seg["uav_alt"].slice])[..., None, :]
        power = state[..., self.seg["uav_power"].slice][..., None, :]  # (..., 1, N)
        received = self.geo.received_dbm(power, d, heights)  # (..., M, N)
        channel = state[..., self.seg["uav_channel"].slice][..., None, :].expand(d.shape)
        same = (channel - channel.gather(-1, k)).abs() < 0.5 / max(1, self.cfg.n_channels)
        others = torch.arange(d.shape[-1]) != k  # (..., M, N)
        return self.geo.sinr_margin(received.gather(-1, k)[..., 0], received, same & others & alive[..., None, :])

    @staticmethod
    def _zone_edge(uav: torch.Tensor, zones: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        if not zones.shape[-2]:
            return torch.full(uav.shape[:-1], FAR, dtype=uav.dtype)
        edge = (uav[..., :, None, :] - zones[..., None, :, :2]).norm(dim=-1) - zones[..., None, :, 2]
        return torch.where(present[..., None, :], edge, torch.full_like(edge, FAR)).amin(-1)

    def flat(self, state: torch.Tensor) -> torch.Tensor:
        if self.kind == "raw":
            return state
        s, lead = self.seg, state.shape[:-1]
        uav = state[..., s["uav_pos"].slice].reshape(*lead, -1, 2)
        gp = state[..., s["gp_pos"].slice].reshape(*lead, -1, 2)
        zones = state[..., s["nfz"].slice].reshape(*lead, -1, 3)
        alive = state[..., s["alive"].slice] > 0.5
        present = state[..., s["nfz_present"].slice] > 0.5
        (d_near, need), edge = self._gp_link(state, gp, uav, alive), self._zone_edge(uav, zones, present)
        uu = (uav[..., :, None, :] - uav[..., None, :, :]).norm(dim=-1)[..., self.iu[0], self.iu[1]]
        sinr = [self._gp_sinr(state, gp, uav, alive)] if self.chan else []
        return torch.cat([state, d_near, need, uu, edge, *sinr], -1)


def distance_potential(state: torch.Tensor, cfg: RelayConfig) -> torch.Tensor:
    """Φ(s) = (d_max_ag - d̄) / (d_max_ag - d_safe_ag): R_dist's formula without its clip, so it keeps
    its slope where R_dist is flat (d̄ > d_max_ag: every UAV far from the GPs). state (..., Ds) -> (...)."""
    seg = state_segments(cfg)
    lead = state.shape[:-1]
    uav = state[..., seg["uav_pos"].slice].reshape(*lead, -1, 2)
    gp = state[..., seg["gp_pos"].slice].reshape(*lead, -1, 2)
    alive = state[..., seg["alive"].slice] > 0.5
    d_m = StateFeatures._gp_nearest(gp, uav, alive).mean(-1) * cfg.area_m
    return (cfg.d_max_ag_m - d_m) / (cfg.d_max_ag_m - cfg.d_safe_ag_m)


def nfz_potential(state: torch.Tensor, cfg: RelayConfig) -> torch.Tensor:
    """Φ(s) = -(mean over live UAVs of how deep each is inside zones, as a fraction of the radius, summed
    over zones): 0 outside every zone, down to -1 per zone at its centre. P_nfz counts a UAV inside as 1
    however deep; this potential's slope points out of the zone. state (..., Ds) -> (...)."""
    seg = state_segments(cfg)
    lead = state.shape[:-1]
    uav = state[..., seg["uav_pos"].slice].reshape(*lead, -1, 2)
    zones = state[..., seg["nfz"].slice].reshape(*lead, -1, 3)
    if not zones.shape[-2]:
        return torch.zeros(lead, dtype=state.dtype)
    alive = state[..., seg["alive"].slice]
    present = state[..., seg["nfz_present"].slice]
    d = (uav[..., :, None, :] - zones[..., None, :, :2]).norm(dim=-1)  # (..., N, K)
    r = zones[..., None, :, 2].clamp_min(1e-6)
    depth = ((r - d) / r).clamp_min(0.0) * present[..., None, :]
    return -(depth.sum(-1) * alive).sum(-1) / alive.sum(-1).clamp_min(1.0)
