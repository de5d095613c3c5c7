"""The NumPy reference as a specification: one behaviour per test (docs/model.md, docs/model-notes.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tirelay import rng
from tirelay.config import RelayConfig
from tirelay.reference import ReferenceEnv
from tirelay.reference_parts import fspl_db, link_prob, relay_connectivity
from tirelay.spec import obs_segments, state_segments
from tirelay.types import INFO_DOC, TERM_NAMES

from reference_helpers import hover, place, random_actions  # noqa: E402  (tests/ is on sys.path)

DTYPES = {"float32": torch.float32, "int32": torch.int32, "bool": torch.bool}


# ---------------------------------------------------------------- formulas


def test_link_prob_is_one_half_at_threshold_and_increases_with_rssi():
    assert link_prob(np.array(-75.0), -75.0, 4.0) == pytest.approx(0.5, abs=1e-15)
    p = link_prob(np.linspace(-120.0, -30.0, 50), -75.0, 4.0)
    assert np.all(np.diff(p) > 0)


def test_fspl_at_one_km_and_2_4_ghz():
    assert fspl_db(np.array(1000.0), 2.4) == pytest.approx(100.0536, abs=1e-3)
    assert fspl_db(np.array(2000.0), 2.4) - fspl_db(np.array(1000.0), 2.4) == pytest.approx(20 * math.log10(2))


def test_link_probability_increases_with_power():
    cfg = RelayConfig(n_uavs=2, n_ground=8, n_nfz=0)
    env = ReferenceEnv(cfg, 1, seed=5)
    low = env.step(hover(env, 10.0)).info
    env.reset(seed=5)
    high = env.step(hover(env, 40.0)).info
    assert torch.all(high["p_ug"] > low["p_ug"])  # same positions, same draws
    assert torch.all(high["p_uu"][0, 0, 1] > low["p_uu"][0, 0, 1])


def test_link_probabilities_follow_the_link_budget_with_step_draws():
    cfg = RelayConfig(n_uavs=2, n_ground=2, n_nfz=0)
    env = ReferenceEnv(cfg, 2, seed=13)
    out = env.step(torch.tensor([[[0.0, 0.0, 30.0], [0.0, 0.0, 40.0]]] * 2))
    uav, gp = env.uav_pos[1].double().numpy(), env.gp_pos[1].double().numpy()
    key = rng.world_key(13, 1, 0, 1)  # world 1, episode 0, the step from t = 0 to 1

    def prob(power, d_m, item, streams, sigma):
        x, f = (rng.draw_bits(key, s, item) for s in streams)
        loss = fspl_db(d_m, 2.4) + sigma * rng.normal(x) - 10 * np.log10(rng.exp1(f))
        return link_prob(power + 3.0 - loss, -75.0, 4.0)[0]

    ag = (rng.S_SHADOW_AG, rng.S_FADE_AG)
    h = 10_000.0 * np.sqrt(((uav[1] - gp[0]) ** 2).sum())
    p_ug = prob(40.0, np.sqrt(h * h + 150.0**2), 1 * 2 + 0, ag, 6.0)  # UAV 1 -> GP 0
    assert out.info["p_ug"][1, 1, 0].item() == pytest.approx(p_ug, rel=1e-6)
    aa = (rng.S_SHADOW_AA, rng.S_FADE_AA)
    h = max(10_000.0 * np.sqrt(((uav[0] - uav[1]) ** 2).sum()), 1.0)
    weaker = min(prob(30.0, h, 0 * 2 + 1, aa, 3.0), prob(40.0, h, 1 * 2 + 0, aa, 3.0))
    assert out.info["p_uu"][1, 0, 1].item() == pytest.approx(weaker, rel=1e-6)


def test_relay_connectivity_through_linked_uavs():
    link_ug = np.array([[True, False], [False, True]])  # GP 0 - UAV 0, GP 1 - UAV 1
    linked = np.array([[False, True], [True, False]])
    assert relay_connectivity(link_ug, linked) == 1.0
    assert relay_connectivity(link_ug, np.zeros((2, 2), bool)) == 0.0


def test_relay_connectivity_over_a_chain_counts_pairs():
    # GPs 0, 1 at the ends of a chain UAV 0 - 1 - 2; GP 2 hears nobody.
    link_ug = np.zeros((3, 3), bool)
    link_ug[0, 0] = link_ug[2, 1] = True
    chain = np.zeros((3, 3), bool)
    chain[0, 1] = chain[1, 0] = chain[1, 2] = chain[2, 1] = True
    assert relay_connectivity(link_ug, chain) == pytest.approx(1 / 3)


def test_relay_connectivity_two_gps_on_one_uav_and_single_gp():
    assert relay_connectivity(np.array([[True, True]]), np.zeros((1, 1), bool)) == 1.0
    assert relay_connectivity(np.array([[True]]), np.zeros((1, 1), bool)) == 0.0


# ------------------------------------------------------------------ API


def test_num_worlds_must_be_positive():
    with pytest.raises(ValueError, match="num_worlds"):
        ReferenceEnv(RelayConfig(), 0)


def test_step_returns_every_info_key_with_its_shape_and_dtype():
    cfg = RelayConfig()
    w, n, m = 3, cfg.n_uavs, cfg.n_ground
    env = ReferenceEnv(cfg, w)
    out = env.step(hover(env))
    sizes = {"W": w, "N": n, "M": m, "obs_dim": cfg.obs_dim, "state_dim": cfg.state_dim, "7": 7}
    assert set(out.info) == set(INFO_DOC)
    for key, doc in INFO_DOC.items():
        shape_text, dtype = doc.split(")")[0] + ")", doc.split(")")[1].split(",")[0].strip()
        shape = tuple(sizes[s.strip()] for s in shape_text.strip("()").split(",") if s.strip())
        assert tuple(out.info[key].shape) == shape, key
        assert out.info[key].dtype == DTYPES[dtype], key
    assert out.obs.shape == (w, n, cfg.obs_dim) and out.obs.dtype == torch.float32
    assert out.state.shape == (w, cfg.state_dim) and out.state.dtype == torch.float32
    assert out.reward.shape == (w,) and out.reward.dtype == torch.float32
    assert out.terminated.shape == (w, n) and out.terminated.dtype == torch.bool
    assert out.truncated.shape == (w,) and out.truncated.dtype == torch.bool


def test_wrong_action_shape_names_the_expected_shape():
    env = ReferenceEnv(RelayConfig(), 2)
    with pytest.raises(ValueError, match=r"\(2, 3, 3\)"):
        env.step(torch.zeros(2, 3, 2))


def test_non_finite_action_names_world_and_agent():
    env = ReferenceEnv(RelayConfig(), 3)
    a = hover(env)
    a[2, 1, 0] = float("nan")
    a[2, 2, 1] = float("inf")
    with pytest.raises(ValueError) as err:
        env.step(a)
    assert str(err.value) == "actions[2, 1] is not finite: [nan, 0.0, 30.0] (world 2, agent uav_1)"


def test_out_of_range_actions_are_clipped():
    env_big = ReferenceEnv(RelayConfig(), 1, seed=2)
    env_max = ReferenceEnv(RelayConfig(), 1, seed=2)
    big = env_big.step(torch.tensor([[[5.0, -5.0, 99.0]] * 3]))
    edge = env_max.step(torch.tensor([[[0.1, -0.1, 50.0]] * 3]))
    assert torch.equal(big.obs, edge.obs) and torch.equal(big.reward, edge.reward)
    assert torch.all(big.info["power_dbm"] == 50.0)


def test_reset_without_seed_advances_episodes_and_with_seed_restarts():
    env = ReferenceEnv(RelayConfig(), 2, seed=4)
    obs0, state0 = env.reset()
    assert env.episode.tolist() == [1, 1]
    obs1, _ = env.reset()
    assert env.episode.tolist() == [2, 2] and not torch.equal(obs0, obs1)
    obs_again, state_again = env.reset(seed=4)
    assert env.episode.tolist() == [0, 0] and env.seed == 4
    assert torch.equal(obs_again, ReferenceEnv(RelayConfig(), 2, seed=4).reset(seed=4)[0])


# --------------------------------------------------------------- movement


def test_uav_moving_off_the_map_is_clipped():
    env = ReferenceEnv(RelayConfig(n_uavs=1, n_nfz=0), 1)
    push = torch.tensor([[[0.1, -0.1, 30.0]]])
    for _ in range(25):  # 0.05 map units per step: 20 steps cross the map
        env.step(push)
    assert env.uav_pos[0, 0].tolist() == [1.0, 0.0]


def test_block_mode_keeps_a_uav_out_of_a_zone():
    env = ReferenceEnv(RelayConfig(n_uavs=1, n_nfz=1, nfz_mode="block"), 1)
    place(env, 0, uav_xy=[[0.3, 0.5]], zones=[[0.5, 0.5, 0.12]])
    for _ in range(5):
        out = env.step(torch.tensor([[[0.1, 0.0, 30.0]]]))
        assert out.info["nfz_violations"][0] == 0
    assert env.uav_pos[0, 0].tolist() == pytest.approx([0.35, 0.5])


def test_destroy_mode_kills_a_uav_that_ends_inside_a_zone():
    env = ReferenceEnv(RelayConfig(n_uavs=2, n_nfz=1, nfz_mode="destroy"), 1)
    place(env, 0, uav_xy=[[0.35, 0.5], [0.9, 0.9]], zones=[[0.5, 0.5, 0.12]])
    out = env.step(torch.tensor([[[0.1, 0.0, 30.0], [0.0, 0.0, 30.0]]]))
    assert out.terminated[0].tolist() == [True, False]
    assert out.info["p_nfz"][0] == 0.5 and out.info["nfz_violations"][0] == 1
    assert torch.all(out.obs[0, 0] == 0) and torch.all(out.info["p_ug"][0, 0] == 0)
    assert out.obs[0, 1, 5 + 3 * 5 + 2] == 0.0  # UAV 1 sees UAV 0 dead
    battery = env.battery_mah[0, 0]
    out = env.step(torch.tensor([[[0.1, 0.1, 30.0], [0.0, 0.0, 30.0]]]))
    assert env.uav_pos[0, 0].tolist() == pytest.approx([0.4, 0.5])  # stays where it died
    assert env.battery_mah[0, 0] == battery and out.info["power_dbm"][0, 0] == 0.0


def test_nfz_penalty_divides_by_uavs_alive_when_the_step_began():
    env = ReferenceEnv(RelayConfig(n_uavs=2, n_nfz=1, nfz_mode="destroy"), 1)
    place(env, 0, uav_xy=[[0.35, 0.5], [0.5, 0.35]], zones=[[0.5, 0.5, 0.12]])
    out = env.step(torch.tensor([[[0.1, 0.0, 30.0], [0.0, 0.0, 30.0]]]))  # UAV 0 lost
    assert out.info["p_nfz"][0] == 0.5
    out = env.step(torch.tensor([[[0.0, 0.0, 30.0], [0.0, 0.1, 30.0]]]))  # UAV 1 lost
    assert out.info["p_nfz"][0] == 1.0 and out.info["done"][0] and not out.truncated[0]


def test_penalty_mode_lets_a_uav_in_and_counts_it():
    env = ReferenceEnv(RelayConfig(n_uavs=1, n_nfz=1), 1)
    place(env, 0, uav_xy=[[0.5, 0.5]], zones=[[0.5, 0.5, 0.1]])
    out = env.step(hover(env))
    assert out.info["p_nfz"][0] == 1.0 and out.info["alive"][0, 0]


def test_gps_stay_on_the_map_at_constant_speed():
    cfg = RelayConfig(n_ground=16, gp_max_speed=0.05, gp_turn_prob=0.2)
    env = ReferenceEnv(cfg, 2, seed=9)
    speed = env.gp_speed
    for _ in range(40):
        env.step(hover(env))
        pos, vel = env.gp_pos, env.gp_vel
        assert torch.all((pos >= 0) & (pos <= 1))
        assert torch.allclose(vel.norm(dim=-1), speed, atol=1e-6)


def test_gps_turn_before_they_move():
    cfg = RelayConfig(n_ground=16, gp_max_speed=0.001, gp_turn_prob=1.0)
    env = ReferenceEnv(cfg, 1, seed=2)
    before, vel_before = env.gp_pos.double(), env.gp_vel
    env.step(hover(env))
    after, vel_after = env.gp_pos.double(), env.gp_vel
    assert not torch.allclose(vel_before, vel_after)  # every GP drew a new heading
    inner = ((before > 0.01) & (before < 0.99)).all(dim=-1)
    assert torch.allclose(after[inner], before[inner] + vel_after[inner].double(), atol=1e-7)


def test_gps_keep_their_heading_without_turns():
    env = ReferenceEnv(RelayConfig(n_ground=16, gp_turn_prob=0.0), 1, seed=2)
    vel = env.gp_vel
    for _ in range(10):
        env.step(hover(env))
    assert torch.equal(env.gp_vel.abs(), vel.abs())


def test_uavs_spawn_outside_zones():
    cfg = RelayConfig(n_uavs=8, n_nfz=8, nfz_r_max=0.2)
    env = ReferenceEnv(cfg, 4, seed=1)
    pos, nfz = env.uav_pos.double(), env.nfz.double()
    d = (pos[:, :, None, :] - nfz[:, None, :, :2]).norm(dim=-1)
    assert torch.all(d >= nfz[:, None, :, 2])


# ------------------------------------------------------------------ energy


def test_hovering_at_30_dbm_costs_hover_plus_one_watt():
    cfg = RelayConfig(n_uavs=1, n_nfz=0)
    env = ReferenceEnv(cfg, 1)
    out = env.step(hover(env, 30.0))
    assert out.info["energy_mah"][0] == pytest.approx(4.0 + 1.0)
    assert env.battery_mah[0, 0] == pytest.approx(cfg.battery_mah - 5.0)
    assert out.info["p_energy"][0] == pytest.approx(5.0 / (cfg.battery_mah / cfg.max_steps))
    assert out.info["p_hover"][0] == 1.0


def test_flight_energy_is_per_metre():
    env = ReferenceEnv(RelayConfig(n_uavs=1, n_nfz=0), 1)
    place(env, 0, uav_xy=[[0.5, 0.5]])
    out = env.step(torch.tensor([[[0.1, 0.0, 30.0]]]))  # 0.05 map units = 500 m
    assert out.info["energy_mah"][0] == pytest.approx(4.0 + 0.004 * 500 + 1.0, rel=1e-6)
    assert out.info["p_hover"][0] == 0.0


def test_batteries_running_out_terminate_uavs_then_the_world():
    cfg = RelayConfig(n_uavs=2, n_nfz=0, battery_mah=20.0)
    env = ReferenceEnv(cfg, 1)
    actions = torch.tensor([[[0.0, 0.0, 50.0], [0.0, 0.0, 0.0]]])  # 104 mAh vs 4.001 mAh a step
    rewards, energies = [], []
    for step in range(1, 6):
        out = env.step(actions)
        rewards.append(out.reward[0].item())
        energies.append(out.info["energy_mah"][0].item())
        if step < 5:
            assert out.terminated[0].tolist() == [True, False] and not out.info["done"][0]
            assert out.info["live_uavs"][0] == 1
    assert out.info["done"][0] and out.terminated[0].all() and not out.truncated[0]
    assert out.info["episode_length"][0] == 5
    assert out.info["episode_return"][0] == pytest.approx(sum(rewards), rel=1e-5)
    assert out.info["episode_energy_mah"][0] == pytest.approx(104.0 + 5 * 4.001, rel=1e-5)
    assert energies[1] == pytest.approx(4.001)  # the dead UAV spends nothing
    assert torch.all(out.info["final_obs"][0] == 0)  # both dead at the end
    # autoreset: the new episode
    assert env.episode[0] == 1 and env.t[0] == 0 and env.alive[0].all()
    assert torch.all(env.battery_mah[0] == 20.0) and torch.all(env.explore[0] == 0)
    assert torch.all(out.obs[0, :, obs_segments(cfg)["own_battery"].start] == 1.0)


def test_truncation_at_max_steps_resets_in_the_same_step():
    cfg = RelayConfig(max_steps=5)
    env = ReferenceEnv(cfg, 2)
    for _ in range(4):
        out = env.step(hover(env))
        assert not out.truncated.any() and not out.info["done"].any()
    out = env.step(hover(env))
    assert out.truncated.all() and out.info["done"].all() and not out.terminated.any()
    assert torch.all(out.info["episode_length"] == 5)
    obs, state = obs_segments(cfg), state_segments(cfg)
    assert torch.all(out.info["final_obs"][..., obs["time"].start] == 1.0)  # t / max_steps of the last step
    assert torch.all(out.obs[..., obs["own_power"].start:obs["time"].stop] == 0.0)  # first obs: power 0, t 0
    assert not torch.equal(out.obs, out.info["final_obs"])
    t = state["time"].start
    assert torch.all(out.info["final_state"][:, t] == 1.0) and torch.all(out.state[:, t] == 0.0)
    assert env.episode.tolist() == [1, 1] and env.t.tolist() == [0, 0]
    terms = out.info["episode_terms"]
    assert terms.shape == (2, len(TERM_NAMES)) and torch.all(terms[:, TERM_NAMES.index("p_hover")] == 5.0)


def test_all_uavs_dying_on_the_last_step_is_termination_not_truncation():
    env = ReferenceEnv(RelayConfig(n_uavs=2, n_nfz=0, battery_mah=20.0, max_steps=5), 1)
    for _ in range(5):
        out = env.step(hover(env, 0.0))  # 4.001 mAh a step: empty after the fifth
    assert out.info["done"][0] and out.terminated[0].all() and not out.truncated[0]


def test_final_keys_are_zero_where_not_done():
    env = ReferenceEnv(RelayConfig(max_steps=3), 1)
    out = env.step(hover(env))
    assert torch.all(out.info["final_obs"] == 0) and out.info["episode_length"][0] == 0


# ---------------------------------------------------------------- rewards


def test_two_uavs_entering_a_new_cell_together_earn_one_over_sqrt2_each():
    env = ReferenceEnv(RelayConfig(n_uavs=2, n_nfz=0), 1)
    place(env, 0, uav_xy=[[0.51, 0.51], [0.52, 0.52]])
    out = env.step(hover(env))
    assert out.info["r_explore"][0] == pytest.approx(1 / math.sqrt(2))  # (2 / sqrt 2) / N
    assert env.explore[0, 10, 10] == 2
    out = env.step(hover(env))
    assert out.info["r_explore"][0] == pytest.approx(0.5)


def test_uavs_too_close_score_minus_one():
    env = ReferenceEnv(RelayConfig(n_uavs=2, n_nfz=0), 1)
    place(env, 0, uav_xy=[[0.5, 0.5], [0.51, 0.5]])  # 100 m apart
    assert env.step(hover(env)).info["r_uav"][0] == -1.0


def test_reward_is_the_weighted_sum_of_its_terms():
    cfg = RelayConfig()
    env = ReferenceEnv(cfg, 4, seed=3)
    out = env.step(random_actions(env, torch.Generator().manual_seed(0)))
    signs = {"r_dist": cfg.w_dist, "r_comm": cfg.w_comm, "r_explore": cfg.w_explore,
             "p_energy": -cfg.w_energy, "p_nfz": -cfg.w_nfz, "p_hover": -cfg.w_hover, "r_uav": cfg.w_uav}
    total = sum(w * out.info[name].double() for name, w in signs.items())
    assert torch.allclose(out.reward.double(), total, atol=1e-5)


def test_coverage_and_links_agree():
    env = ReferenceEnv(RelayConfig(), 4, seed=6)
    out = env.step(hover(env, 40.0))
    assert torch.equal(out.info["link_ug"], out.info["p_ug"] >= 0.5)
    assert torch.equal(out.info["covered"], out.info["link_ug"].any(dim=1))
    assert torch.allclose(out.info["coverage"], out.info["covered"].float().mean(dim=1))
    p_uu = out.info["p_uu"]
    assert torch.equal(p_uu, p_uu.transpose(1, 2)) and torch.all(torch.diagonal(p_uu, dim1=1, dim2=2) == 0)


# ------------------------------------------------------ observation, state


def test_first_observation_layout():
    cfg = RelayConfig(n_uavs=3, n_ground=5, n_nfz=3, obs_nfz=4)
    env = ReferenceEnv(cfg, 1, seed=8)
    obs, state = env.reset(seed=8)
    pos, gp, nfz = env.uav_pos[0].double(), env.gp_pos[0].double(), env.nfz[0].double()
    o = obs[0, 1]
    assert torch.equal(o[:2], env.uav_pos[0, 1])
    assert o[2:5].tolist() == [1.0, 0.0, 0.0]
    assert torch.equal(o[5:15], (gp - pos[1]).float().reshape(-1))
    assert torch.all(o[15:20] == 0)  # no GP covered yet
    assert torch.equal(o[20:24], (pos[[0, 2]] - pos[1]).float().reshape(-1))
    assert o[24:26].tolist() == [1.0, 1.0]
    slots = o[26:].reshape(4, 4)
    edge = (nfz[:, :2] - pos[1]).norm(dim=-1) - nfz[:, 2]
    order = torch.argsort(edge, stable=True)
    assert torch.equal(slots[:3, :2], (nfz[order, :2] - pos[1]).float())
    assert torch.equal(slots[:3, 2], nfz[order, 2].float()) and slots[:3, 3].tolist() == [1.0] * 3
    assert torch.all(slots[3] == 0)
    assert torch.equal(state[0, :6], env.uav_pos[0].reshape(-1))
    assert torch.equal(state[0, 6:16], env.gp_pos[0].reshape(-1))
    assert torch.equal(state[0, 16:25], env.nfz[0].reshape(-1))


def test_power_is_normalised_in_the_observation():
    cfg = RelayConfig(n_uavs=1, n_nfz=0, power_min_dbm=10.0, power_max_dbm=40.0)
    env = ReferenceEnv(cfg, 1)
    out = env.step(hover(env, 20.0))
    assert out.obs[0, 0, 3].item() == pytest.approx(1 / 3)
