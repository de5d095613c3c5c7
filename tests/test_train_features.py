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
