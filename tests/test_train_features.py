"""The learners' inputs: the layout spec against the reference, rich features against the true world
state, the shaping potential against the env's R_dist, and the set encoder's invariances."""

from __future__ import annotations

import math

import env_helpers
import pytest
import torch
from tirelay.train.config import TrainConfig
from tirelay.train.networks.features import (
    ObsFeatures,
    StateFeatures,
    distance_potential,
)
from tirelay.train.networks.models import make_actor, make_critic

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.policies import make_policy
from tirelay.spec import layout_table, obs_segments, segments_size, state_segments

CFG = RelayConfig(n_uavs=3, n_ground=5, n_nfz=(2, 4))


def stepped_env(cfg: RelayConfig = CFG, worlds: int = 16, steps: int = 7) -> RelayEnv:
    return env_helpers.stepped_env(cfg, worlds, steps, seed=3, policy_seed=1)


def test_segments_cover_the_flat_vectors_in_order():
    for cfg in (CFG, RelayConfig(n_uavs=1, n_ground=2, obs_nfz=0), RelayConfig(n_uavs=5, n_ground=7)):
        assert segments_size(obs_segments(cfg)) == cfg.obs_dim
        assert segments_size(state_segments(cfg)) == cfg.state_dim


def test_the_docs_layout_tables_are_the_specs():
    from pathlib import Path

    notes = (Path(__file__).resolve().parents[1] / "docs" / "model-notes.md").read_text()
    assert layout_table(obs_segments(RelayConfig())) in notes
    assert layout_table(state_segments(RelayConfig())) in notes
    altitude = RelayConfig(altitude_mode="action")
    assert layout_table(obs_segments(altitude)) in notes and layout_table(state_segments(altitude)) in notes


def test_observation_segments_hold_what_they_name():
    env = stepped_env()
    seg = obs_segments(CFG)
    obs, uav, gp = env.obs, env.uav_pos, env.gp_pos
    for i in range(CFG.n_uavs):
        o = obs[:, i]
        torch.testing.assert_close(o[:, seg["own_pos"].slice], uav[:, i])
        rel = o[:, seg["gp_rel"].slice].view(-1, CFG.n_ground, 2)
        torch.testing.assert_close(rel, gp - uav[:, i:i + 1], atol=1e-6, rtol=0)
        others = [k for k in range(CFG.n_uavs) if k != i]
        rel_u = o[:, seg["uav_rel"].slice].view(-1, CFG.n_uavs - 1, 2)
        torch.testing.assert_close(rel_u, uav[:, others] - uav[:, i:i + 1], atol=1e-6, rtol=0)
    state_seg = state_segments(CFG)
    torch.testing.assert_close(env.state[:, state_seg["gp_pos"].slice].view(-1, CFG.n_ground, 2), gp)
    torch.testing.assert_close(env.state[:, state_seg["alive"].slice], env.alive.float())


def test_rich_features_match_the_true_geometry():
    env = stepped_env()
    e = ObsFeatures("rich", CFG).entities(env.obs)
    d = torch.cdist(env.gp_pos.double(), env.uav_pos.double()).float()  # (W, M, N)
    nearest = d.argmin(2)
    for i in range(CFG.n_uavs):
        torch.testing.assert_close(e["gp"][:, i, :, 3], d[:, :, i], atol=1e-5, rtol=0)
        assert torch.equal(e["gp"][:, i, :, 4] > 0.5, nearest == i)
    # power needed: the heuristic's link budget (6 dB margin), normalised to the power range
    heur = make_policy("heuristic", CFG)
    d3 = torch.sqrt((d * CFG.area_m) ** 2 + CFG.uav_altitude_m ** 2)
    want = (heur._budget_power(d3) - CFG.power_min_dbm) / (CFG.power_max_dbm - CFG.power_min_dbm)
    got = e["gp"][..., 5].transpose(1, 2)
    inside = (want > 1e-4) & (want < 1 - 1e-4)  # the heuristic clamps to the power range
    torch.testing.assert_close(got[inside], want[inside], atol=1e-4, rtol=0)
    assert e["gp"].shape[-1] == 6 and ObsFeatures("rich", CFG).flat(env.obs).shape[-1] == ObsFeatures("rich", CFG).dim


def test_zone_features_give_edge_distance_and_inside():
    env = stepped_env()
    e = ObsFeatures("rich", CFG).entities(env.obs)
    nfz = e["nfz"]
    present = nfz[..., 3] > 0.5
    edge = nfz[..., :2].norm(dim=-1) - nfz[..., 2]
    torch.testing.assert_close(nfz[..., 4][present], edge[present])
    assert torch.equal(nfz[..., 5] > 0.5, present & (edge < 0))
    assert not bool(nfz[..., 4:][~present].any())


def test_the_potential_is_r_dist_without_its_clip():
    cfg = CFG.replace(nfz_mode="penalty")
    env = RelayEnv(cfg, 64, seed=5)
    env.reset()
    heur = make_policy("heuristic", cfg)
    for _ in range(12):  # the heuristic spreads the UAVs, so R_dist crosses its clip range
        res = env.step(heur(env))
        phi = distance_potential(env.state, cfg)
        torch.testing.assert_close(res.info["r_dist"], phi.clamp(0.0, 1.0), atol=1e-5, rtol=0)
    assert bool((phi > 0).any()) and bool((phi < 1).all())


def test_rich_state_features_hold_nearest_uav_distances():
    env = stepped_env()
    sf = StateFeatures("rich", CFG)
    x = sf.flat(env.state)
    M = CFG.n_ground
    d_near = torch.cdist(env.gp_pos, env.uav_pos).amin(2)
    torch.testing.assert_close(x[:, CFG.state_dim:CFG.state_dim + M], d_near, atol=1e-5, rtol=0)
    assert x.shape[-1] == sf.dim


# ------------------------------------------------------------ set encoder
def set_actor(cfg: RelayConfig = CFG):
    tc = TrainConfig(algo="mappo", encoder="set", hidden=16, seeds=2)
    actor = make_actor(2, cfg, tc)
    for s in range(2):
        actor.init_replica(s, torch.Generator().manual_seed(s))
    with torch.no_grad():  # a non-trivial head (the output layer starts at gain 0.01)
        actor.net.head.weights[-1].mul_(100.0)
    return actor


def permuted(obs: torch.Tensor, cfg: RelayConfig, gp_perm, uav_perm, nfz_perm) -> torch.Tensor:
    seg = obs_segments(cfg)
    out = obs.clone()
    lead = obs.shape[:-1]
    for name, perm in (("gp_rel", gp_perm), ("gp_covered", gp_perm), ("uav_rel", uav_perm),
                       ("uav_alive", uav_perm), ("nfz", nfz_perm)):
        s = seg[name]
        block = obs[..., s.slice].reshape(*lead, s.count, s.width)
        out[..., s.slice] = block[..., perm, :].reshape(*lead, -1)
    return out


def test_set_actor_is_invariant_to_the_order_of_gps_uavs_and_zones():
    env = stepped_env()
    actor = set_actor()
    obs = env.obs.reshape(1, -1, CFG.obs_dim).expand(2, -1, -1)
    ref = actor.mean(obs)
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        p = permuted(obs, CFG, torch.randperm(CFG.n_ground, generator=g),
                     torch.randperm(CFG.n_uavs - 1, generator=g), torch.randperm(CFG.obs_nfz, generator=g))
        torch.testing.assert_close(actor.mean(p), ref, atol=1e-5, rtol=1e-5)
    # a change the policy must see: moving one GP moves the output
    moved = obs.clone()
    moved[..., obs_segments(CFG)["gp_rel"].start] += 0.3
    assert not torch.allclose(actor.mean(moved), ref, atol=1e-4)
    assert ref.abs().max() > 1e-3


def test_set_networks_run_at_other_team_sizes():
    actor = set_actor()
    critic = make_critic(2, 1, CFG, TrainConfig(algo="mappo", encoder="set", hidden=16, seeds=2))
    for s in range(2):
        critic.init_replica(s, torch.Generator().manual_seed(s))
    for n, m in ((1, 3), (6, 9)):
        cfg = CFG.replace(n_uavs=n, n_ground=m)
        env = stepped_env(cfg, worlds=4, steps=2)
        out = actor.for_env(cfg).mean(env.obs.reshape(1, -1, cfg.obs_dim).expand(2, -1, -1))
        assert out.shape == (2, 4 * n, 3) and bool(torch.isfinite(out).all())
        critic.features = StateFeatures("rich", cfg)
        v = critic(env.state[None].expand(2, -1, -1))
        assert v.shape == (2, 4) and bool(torch.isfinite(v).all())


def test_set_encoder_config_resolves_a_shared_actor_on_rich_features():
    tc = TrainConfig(algo="mappo", encoder="set")
    assert tc.features == "rich" and tc.share_policy
    assert TrainConfig(algo="mappo").features == "raw"
    with pytest.raises(ValueError, match="features must be 'rich'"):
        TrainConfig(algo="mappo", encoder="set", features="raw")
    with pytest.raises(ValueError, match="encoder/features/shield/orbit apply to mixgreedy and mappo"):
        TrainConfig(algo="masac", features="rich")
    assert math.isclose(TrainConfig(algo="mappo", shaping=2).shaping, 2.0)


# ------------------------------------------------ co-channel interference (docs/model.md §14)
CO = CFG.replace(interference="cochannel", n_channels=2)  # UAVs 0 and 2 share channel 0, UAV 1 is alone


def hand_sinr_margin(cfg: RelayConfig, power_dbm, tx_xy, gp_xy, interferers) -> torch.Tensor:
    """(SINR - sinr_th) / 20 dB of the free-space link tx -> gp against `interferers` (list of
    (power_dbm, xy)), in float64, clipped as the features clip it."""
    def received_mw(p, xy):
        d = torch.sqrt(((xy - gp_xy).double().norm(dim=-1) * cfg.area_m) ** 2 + cfg.uav_altitude_m ** 2)
        fspl = 20 * torch.log10(d / 1000) + 20 * math.log10(cfg.freq_ghz) + 92.45
        return 10 ** ((p.double() + cfg.g_ant_db - fspl) / 10)
    noise = 10 ** (cfg.noise_dbm / 10) + sum(received_mw(p, xy) for p, xy in interferers)
    sinr = 10 * torch.log10(received_mw(power_dbm, tx_xy) / noise)
    return ((sinr - cfg.sinr_th_db) / 20.0).clamp(-1.5, 1.5)


def test_rich_actor_features_carry_the_channel_segments_with_interference():
    env = stepped_env(CO)
    f = ObsFeatures("rich", CO)
    e, seg = f.entities(env.obs), obs_segments(CO)
    assert f.flat(env.obs).shape[-1] == f.dim
    assert {k: e[k].shape[-1] for k in ("own", "gp", "uav", "nfz")} == f.widths == {"own": 13, "gp": 7, "uav": 7, "nfz": 6}
    torch.testing.assert_close(e["own"][..., seg["own_channel"].start], env.obs[..., seg["own_channel"].start])
    torch.testing.assert_close(e["uav"][..., -2], env.obs[..., seg["uav_power"].slice])
    torch.testing.assert_close(e["uav"][..., -1], env.obs[..., seg["uav_same_channel"].slice])
    # UAV 1 has a channel of its own: its flags are 0; UAVs 0 and 2 see each other as co-channel
    assert not bool(e["uav"][:, 1, :, -1].any())
    assert bool((e["uav"][:, 0, 1, -1] == 1).all()) and bool((e["uav"][:, 2, 0, -1] == 1).all())


def test_the_actor_sinr_margin_is_own_link_against_the_live_co_channel_neighbours():
    env = stepped_env(CO)
    e = ObsFeatures("rich", CO).entities(env.obs)
    power, uav, gp, alive = env.power_dbm, env.uav_pos, env.gp_pos, env.alive
    for i, k in ((0, 2), (2, 0), (1, None)):
        for w in range(env.num_worlds):
            others = [(power[w, k], uav[w, k])] if k is not None and bool(alive[w, k]) else []
            want = hand_sinr_margin(CO, power[w, i], uav[w, i], gp[w], others)
            torch.testing.assert_close(e["gp"][w, i, :, -1].double(), want, atol=2e-4, rtol=0)


def test_rich_state_features_carry_powers_channels_and_the_nearest_link_sinr():
    env = stepped_env(CO)
    sf = StateFeatures("rich", CO)
    e, seg = sf.entities(env.state), state_segments(CO)
    assert sf.flat(env.state).shape[-1] == sf.dim
    assert e["uav"].shape[-1] == sf.widths["uav"] == 8 and e["gp"].shape[-1] == sf.widths["gp"] == 6
    torch.testing.assert_close(e["uav"][..., -2], env.state[..., seg["uav_power"].slice])
    torch.testing.assert_close(e["uav"][..., -1], env.state[..., seg["uav_channel"].slice])
    power, uav, gp, alive = env.power_dbm, env.uav_pos, env.gp_pos, env.alive
    d = torch.where(alive[:, None, :], torch.cdist(gp, uav), torch.full((1,), 9.0)).argmin(2)  # (W, M)
    channel = torch.arange(CO.n_uavs) % CO.n_channels
    for w in range(env.num_worlds):
        for j in range(CO.n_ground):
            n = int(d[w, j])
            others = [(power[w, v], uav[w, v]) for v in range(CO.n_uavs)
                      if v != n and bool(alive[w, v]) and channel[v] == channel[n]]
            want = hand_sinr_margin(CO, power[w, n], uav[w, n], gp[w, j:j + 1], others)
            torch.testing.assert_close(e["gp"][w, j, -1:].double(), want, atol=2e-4, rtol=0)
    torch.testing.assert_close(sf.flat(env.state)[:, -CO.n_ground:], e["gp"][..., -1])


def test_without_interference_the_rich_features_have_no_channel_columns():
    assert ObsFeatures("rich", CFG).widths == {"own": 12, "gp": 6, "uav": 5, "nfz": 6}
    assert StateFeatures("rich", CFG).widths == {"ctx": 1, "uav": 6, "gp": 5, "nfz": 4}


def test_the_strong_recipe_networks_run_under_interference():
    env = stepped_env(CO, worlds=4, steps=2)
    for encoder in ("mlp", "set"):
        tc = TrainConfig(algo="mappo", features="rich", encoder=encoder, hidden=16, seeds=2)
        actor, critic = make_actor(2, CO, tc), make_critic(2, 1, CO, tc)
        for s in range(2):
            actor.init_replica(s, torch.Generator().manual_seed(s))
            critic.init_replica(s, torch.Generator().manual_seed(s))
        obs = env.obs.reshape(1, -1, CO.obs_dim).expand(actor.pop, -1, -1)
        assert bool(torch.isfinite(ObsFeatures("rich", CO).flat(obs)).all())
        assert actor.mean(obs).shape[-1] == CO.act_dim and bool(torch.isfinite(actor.mean(obs)).all())
        assert bool(torch.isfinite(critic(env.state[None].expand(critic.pop, -1, -1))).all())
    with pytest.raises(ValueError, match="interference='none'; the env has .* interference='cochannel'"):
        set_actor().for_env(CO)
