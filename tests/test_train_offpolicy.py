"""MADDPG and MASAC building blocks: the replay buffer, TD targets, soft updates, the entropy
temperature, the squashed-Gaussian density, population independence, checkpoints and the CLI."""

from __future__ import annotations

import copy
import csv
import math

import pytest
import torch

from tirelay.config import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.config import TrainConfig
from tirelay.train.learners.masac import alpha_loss
from tirelay.train.networks.offpolicy_nets import SquashedGaussianActor, soft_update, squashed_gaussian_log_prob
from tirelay.train.learners.replay import ReplayBuffer

# max_steps=10 crosses truncations; destroy mode, many zones and small batteries add deaths
ENV = RelayConfig(n_uavs=2, n_ground=3, max_steps=10, nfz_mode="destroy", n_nfz=6, battery_mah=400.0)
BASE = dict(worlds=16, rollout_steps=8, hidden=16, steps=10_000, warmup_steps=32, batch_size=32,
            buffer_size=200, updates_per_step=1.0)


# ------------------------------------------------------------------- replay buffer
def _step_batch(S: int, Wr: int, N: int, value: float) -> dict[str, torch.Tensor]:
    """One env step's transitions, every float field `value` + world index (never 0)."""
    v = value + torch.arange(Wr, dtype=torch.float32)
    v = v[None].expand(S, Wr) + 1000.0 * torch.arange(S)[:, None]  # replica s adds 1000 s
    return {"obs": v[..., None, None].expand(S, Wr, N, 5), "state": v[..., None].expand(S, Wr, 4),
            "action": v[..., None, None].expand(S, Wr, N, 3), "reward": v,
            "next_obs": v[..., None, None].expand(S, Wr, N, 5), "next_state": v[..., None].expand(S, Wr, 4),
            "terminated": torch.zeros(S, Wr, N, dtype=torch.bool), "alive": torch.ones(S, Wr, N, dtype=torch.bool),
            "truncated": torch.zeros(S, Wr, dtype=torch.bool)}


def test_sampling_never_returns_unwritten_slots_before_or_after_wrap_around():
    S, Wr, N, C = 2, 4, 2, 10
    buf = ReplayBuffer(S, C, Wr, N, obs_dim=5, state_dim=4)
    gens = [torch.Generator().manual_seed(s) for s in range(S)]
    written = {s: set() for s in range(S)}
    for step in range(7):  # 28 transitions into 10 slots: wraps twice
        batch = _step_batch(S, Wr, N, value=10.0 * (step + 1))
        buf.add(**batch)
        for s in range(S):
            written[s] |= set(batch["reward"][s].tolist())
        assert buf.size == min(Wr * (step + 1), C)
        out = buf.sample(500, gens)
        for s in range(S):
            got = set(out["reward"][s].tolist())
            assert 0.0 not in got  # unwritten slots hold zeros
            assert got <= written[s]
            live = set(buf.data["reward"][s].tolist())  # what the ring holds now (old steps overwritten)
            assert got <= live
        # every field of a sampled transition comes from the same slot
        assert torch.equal(out["obs"][..., 0, 0], out["reward"]) and torch.equal(out["next_state"][..., 0],
                                                                                  out["reward"])
    # after wrap-around the ring holds exactly the newest C transitions of each replica
    newest = sorted(_step_batch(S, Wr, N, 70.0)["reward"][0].tolist() + _step_batch(S, Wr, N, 60.0)["reward"][0].tolist()
                    + _step_batch(S, Wr, N, 50.0)["reward"][0].tolist()[2:])
    assert sorted(buf.data["reward"][0].tolist()) == newest
    assert sorted(buf.data["reward"][1].tolist()) == [x + 1000.0 for x in newest]


def test_a_replica_samples_only_its_own_ring_with_its_own_generator():
    S, Wr, N = 3, 4, 2
    buf = ReplayBuffer(S, 8, Wr, N, obs_dim=5, state_dim=4)
    buf.add(**_step_batch(S, Wr, N, 1.0))
    idx = buf.sample_indices(64, [torch.Generator().manual_seed(s) for s in (5, 6, 7)])
    solo = torch.randint(0, 4, (64,), generator=torch.Generator().manual_seed(6))
    assert torch.equal(idx[1], solo)
    out = buf.gather(idx)
    for s in range(S):
        assert bool(((out["reward"][s] >= 1000 * s) & (out["reward"][s] < 1000 * s + 100)).all())


def test_the_buffer_refuses_a_capacity_below_one_env_step():
    with pytest.raises(ValueError, match="buffer_size=3 is smaller than one env step"):
        ReplayBuffer(1, 3, 4, 2, obs_dim=5, state_dim=4)


def test_stored_next_obs_and_state_of_finished_worlds_are_the_final_ones():
    env_cfg = RelayConfig(n_uavs=2, n_ground=3, max_steps=3)
    learner = make_learner(env_cfg, TrainConfig(algo="maddpg", **{**BASE, "warmup_steps": 1000}))
    for _ in range(3):  # the third step truncates every world
        learner.step()
    buf, info = learner.buffer, learner.env.info
    last = slice(2 * learner.Wr, 3 * learner.Wr)
    assert bool(buf.data["truncated"][0, last].all()) and not bool(buf.data["terminated"][0, last].all(-1).any())
    torch.testing.assert_close(buf.data["next_state"][0, last], info["final_state"])
    torch.testing.assert_close(buf.data["next_obs"][0, last], info["final_obs"])
    assert not torch.equal(buf.data["next_state"][0, last], learner.env.state)  # not the autoreset one
    # inside an episode, next_state is the next step's state
    torch.testing.assert_close(buf.data["next_state"][0, :learner.Wr], buf.data["state"][0, learner.Wr:2 * learner.Wr])


# --------------------------------------------------------------------- TD targets
def _hand_batch(learner) -> dict[str, torch.Tensor]:
    """4 transitions: ordinary, truncated, one UAV died (world goes on), all UAVs died (terminated)."""
    g = torch.Generator().manual_seed(0)
    S, N, B, D, Ds = 1, learner.N, 4, learner.D, learner.Ds
    term = torch.tensor([[False, False], [False, False], [True, False], [True, True]])[None]
    return {"obs": torch.rand(S, B, N, D, generator=g), "state": torch.rand(S, B, Ds, generator=g),
            "action": torch.rand(S, B, N, 3, generator=g) * 2 - 1, "reward": torch.tensor([[1.0, 2.0, 3.0, 4.0]]),
            "next_obs": torch.rand(S, B, N, D, generator=g), "next_state": torch.rand(S, B, Ds, generator=g),
            "terminated": term, "alive": torch.ones(S, B, N, dtype=torch.bool),
            "truncated": torch.tensor([[False, True, False, False]])}


def test_maddpg_td_target_cuts_only_at_world_termination_and_bootstraps_through_truncation():
    learner = make_learner(ENV, TrainConfig(algo="maddpg", **BASE, gamma=0.9))
    batch = _hand_batch(learner)
    y = learner.td_targets(batch)[0]
    with torch.no_grad():
        nxt = batch["next_obs"][0].transpose(0, 1)  # (N, B, D): member i is UAV i
        a = learner.actor_target.mean(nxt).transpose(0, 1)  # (B, N, 3)
        a = a * (~batch["terminated"][0])[..., None]  # a dead UAV's slot is zero
        q = learner.critic_target.mlp(torch.cat([batch["next_state"][0], a.flatten(1)], -1)[None])[0, :, 0]
    want = batch["reward"][0] + 0.9 * q * torch.tensor([1.0, 1.0, 1.0, 0.0])
    torch.testing.assert_close(y, want)
    assert y[3] == 4.0  # terminated: the reward alone
    assert y[1] != 2.0  # truncated: bootstrapped


def test_masac_td_target_cuts_only_at_world_termination_and_bootstraps_through_truncation():
    learner = make_learner(ENV, TrainConfig(algo="masac", **BASE, gamma=0.9))
    batch = _hand_batch(learner)
    state = copy.deepcopy([g.get_state() for g in learner.gens])
    y = learner.td_targets(batch)[0]
    for g, st in zip(learner.gens, state):  # replay the same reparameterisation noise
        g.set_state(st)
    with torch.no_grad():
        noise = learner._draw_noise(4)
        a, logp = learner.actor.rsample(batch["next_obs"][0].transpose(0, 1), noise)  # (N, B, 3), (N, B)
        live = ~batch["terminated"][0]  # (B, N)
        a = a.transpose(0, 1) * live[..., None]
        x = torch.cat([batch["next_state"][0], a.flatten(1)], -1)[None].expand(2, 4, -1)
        q = learner.critic_target.mlp(x)[..., 0].min(0).values
        soft = q - (learner.tc.alpha_init * logp.T * live).sum(-1)
    want = batch["reward"][0] + 0.9 * soft * torch.tensor([1.0, 1.0, 1.0, 0.0])
    torch.testing.assert_close(y, want)
    assert y[3] == 4.0


# ------------------------------------------------------------ networks and rules
def test_soft_update_moves_targets_by_tau_toward_the_online_weights():
    online, target = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(target, online, 0.1)
    for t, b, o in zip(target.parameters(), before, online.parameters()):
        torch.testing.assert_close(t, 0.1 * o + 0.9 * b)


@pytest.mark.parametrize("entropy, direction", [(-6.0, +1), (0.0, -1)])
def test_the_entropy_temperature_moves_toward_its_target(entropy, direction):
    # target entropy -3 per UAV: entropy -6 (below) must raise α, entropy 0 (above) must lower it
    log_alpha = torch.nn.Parameter(torch.zeros(1, 2))
    opt = torch.optim.Adam([log_alpha], lr=0.01)
    log_prob = torch.full((1, 64, 2), -entropy)  # log π = -entropy
    for _ in range(5):
        opt.zero_grad()
        alpha_loss(log_alpha, log_prob, torch.ones(1, 64, 2, dtype=torch.bool), target_entropy=-3.0).sum().backward()
        opt.step()
    assert bool((torch.sign(log_alpha.detach()) == direction).all())


def test_squashed_gaussian_log_prob_matches_a_direct_computation():
    g = torch.Generator().manual_seed(0)
    mu, log_std = torch.randn(5, 7, 3, generator=g), torch.randn(5, 7, 3, generator=g) * 0.5
    u = mu + log_std.exp() * torch.randn(5, 7, 3, generator=g) * 2  # some far in the tails
    got = squashed_gaussian_log_prob(u, mu, log_std)
    normal = torch.distributions.Normal(mu.double(), log_std.double().exp())
    direct = (normal.log_prob(u.double()) - torch.log(1 - torch.tanh(u.double()) ** 2)).sum(-1)
    torch.testing.assert_close(got.double(), direct, rtol=1e-4, atol=1e-4)
    # and as the density of a = tanh(u) (torch's TanhTransform)
    squashed = torch.distributions.TransformedDistribution(normal, [torch.distributions.TanhTransform()])
    a = torch.tanh(u.double()).clamp(-1 + 1e-12, 1 - 1e-12)
    ok = a.abs().amax(-1) < 0.999  # where atanh(a) is still well conditioned
    torch.testing.assert_close(got.double()[ok], squashed.log_prob(a).sum(-1)[ok], rtol=1e-3, atol=1e-3)


def test_the_squashed_actor_log_prob_is_of_its_own_samples():
    actor = SquashedGaussianActor(1, 2, 4, 8, 1, "relu")
    actor.init_replica(0, torch.Generator().manual_seed(0))
    obs, noise = torch.randn(2, 6, 4), torch.randn(2, 6, 3)
    a, logp = actor.rsample(obs, noise)
    mu, log_std = actor.dist(obs)
    torch.testing.assert_close(a, torch.tanh(mu + log_std.exp() * noise))
    u = (mu + log_std.exp() * noise).double()  # the pre-squash sample; its density, computed directly
    normal = torch.distributions.Normal(mu.double(), log_std.double().exp())
    direct = (normal.log_prob(u) - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)
    torch.testing.assert_close(logp.double(), direct, rtol=1e-4, atol=1e-4)
    assert bool((a.abs() < 1).all())


# --------------------------------------------------------------- whole learners
def _run(tc: TrainConfig, iterations: int = 3):
    learner = make_learner(ENV, tc)
    return learner, [learner.iterate() for _ in range(iterations)]


@pytest.mark.parametrize("algo", ["maddpg", "masac"])
def test_a_population_replica_equals_its_solo_run(algo):
    pop, pop_m = _run(TrainConfig(algo=algo, **BASE, seeds=3, seed=4))
    solo, solo_m = _run(TrainConfig(algo=algo, **BASE, seeds=1, seed=5))  # replica 1 of the population
    assert solo.updates > 0 and int(solo.buffer.data["terminated"].sum()) > 0  # learned, and UAVs died
    N = ENV.n_uavs
    for p_pop, p_solo in zip(pop.actor.parameters(), solo.actor.parameters(), strict=True):
        torch.testing.assert_close(p_pop[N:2 * N], p_solo, rtol=1e-4, atol=1e-5)
    K = pop.critic.k
    for p_pop, p_solo in zip(pop.critic.parameters(), solo.critic.parameters(), strict=True):
        torch.testing.assert_close(p_pop[K:2 * K], p_solo, rtol=1e-4, atol=1e-5)
    for mp, ms in zip(pop_m, solo_m):
        for key in ("return_mean", "policy_loss", "value_loss", "q_mean"):
            torch.testing.assert_close(mp[key][1], ms[key][0], rtol=1e-3, atol=1e-5, equal_nan=True)


def test_warm_up_acts_uniformly_and_learns_nothing():
    learner = make_learner(ENV, TrainConfig(algo="maddpg", **{**BASE, "warmup_steps": 10_000}))
    before = [p.detach().clone() for p in learner.actor.parameters()]
    m = learner.iterate()
    assert learner.updates == 0 and math.isnan(float(m["value_loss"][0]))
    for a, b in zip(learner.actor.parameters(), before):
        assert torch.equal(a, b)
    acts = learner.buffer.data["action"][0, :learner.buffer.size]
    assert float(acts.min()) < -0.9 and float(acts.max()) > 0.9 and abs(float(acts.mean())) < 0.1


def test_updates_per_step_sets_the_gradient_steps_per_env_step():
    learner, _ = _run(TrainConfig(algo="maddpg", **{**BASE, "warmup_steps": 16, "updates_per_step": 0.5}), 2)
    # 16 env steps of 16 worlds; learning starts after the first (16 world-steps): 15 steps x 0.5
    assert learner.learn_steps == 15 and learner.updates == 7


def test_flags_that_do_not_apply_to_the_off_policy_baselines_are_refused():
    with pytest.raises(ValueError, match="eps .* applies to mixgreedy only"):
        TrainConfig(algo="masac", eps=0.5)
    with pytest.raises(ValueError, match="share_policy is not available for maddpg"):
        TrainConfig(algo="maddpg", share_policy=True)
    with pytest.raises(ValueError, match="buffer_size=8 must hold at least one env step of the 16 worlds"):
        TrainConfig(algo="maddpg", worlds=16, buffer_size=8)


# --------------------------------------------------------- checkpoints and CLI
def _rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_s", "sps")} for r in csv.DictReader(f)]


def test_masac_resume_after_a_kill_equals_an_uninterrupted_run(tmp_path):
    from tirelay.train.checkpoint import load_checkpoint
    from tirelay.train.runner import train

    tc = TrainConfig(algo="masac", **{**BASE, "steps": 16 * 8 * 5}, seeds=2, checkpoint_every=2)
    full = train(tmp_path / "full", ENV, tc, progress=False)
    killed = train(tmp_path / "killed", ENV, tc, progress=False, stop_after=3)
    assert killed.iteration == 3 and load_checkpoint(tmp_path / "killed")["learner"]["iteration"] == 2
    resumed = train(tmp_path / "killed", resume=True, progress=False)
    assert resumed.iteration == full.iteration == 5 and resumed.updates == full.updates > 0
    for name in ("actor", "critic", "critic_target"):
        for a, b in zip(getattr(resumed, name).parameters(), getattr(full, name).parameters(), strict=True):
            assert torch.equal(a, b), name
    assert torch.equal(resumed.log_alpha, full.log_alpha)
    assert _rows(tmp_path / "killed") == _rows(tmp_path / "full")
    assert (tmp_path / "killed" / "learning_curve.png").exists()


def test_load_policy_of_an_off_policy_run_acts_with_the_tanh_mean(tmp_path):
    from tirelay.env import RelayEnv
    from tirelay.train.checkpoint import load_policy
    from tirelay.train.runner import train

    learner = train(tmp_path, ENV, TrainConfig(algo="maddpg", **{**BASE, "steps": 16 * 8 * 2}, seeds=2),
                    progress=False)
    policy, cfg = load_policy(tmp_path, replica=1, deterministic=True)
    env = RelayEnv(cfg, 4, seed=7)
    obs = env.obs.transpose(0, 1)  # (N, W, D)
    mean = learner.actor.mean(obs.repeat(2, 1, 1))[2:4].detach()  # replica 1's UAVs
    low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
    torch.testing.assert_close(policy(env), (low + (mean + 1) / 2 * (high - low)).transpose(0, 1))
    stochastic, _ = load_policy(tmp_path, replica=1, deterministic=False)
    a = stochastic(env)
    assert not torch.equal(a, policy(env)) and bool(((a >= low) & (a <= high)).all())


@pytest.mark.parametrize("algo", ["maddpg", "masac"])
def test_train_and_eval_commands_run_an_off_policy_algo(tmp_path, algo):
    import json

    from tirelay.cli import main

    out = tmp_path / "run"
    small = ["--set", "n_uavs=2", "--set", "n_ground=3", "--set", "max_steps=10"]
    assert main(["train", "--algo", algo, "--steps", "80", "--seeds", "2", "--worlds", "8", "--rollout-steps", "5",
                 "--hidden", "8", "--warmup-steps", "16", "--batch-size", "8", "--buffer-size", "64",
                 "--no-progress", "--out", str(out), *small]) == 0
    for name in ("config.toml", "metrics.csv", "checkpoint.pt", "learning_curve.png"):
        assert (out / name).exists(), name
    rows = _rows(out)
    assert len(rows) == 2 * 2 and rows[-1]["value_loss"] and rows[-1]["q_mean"] and rows[-1]["approx_kl"] == ""
    assert bool(rows[-1]["alpha"]) == (algo == "masac") and bool(rows[-1]["noise_std"]) == (algo == "maddpg")
    js = tmp_path / "e.json"
    assert main(["eval", "--checkpoint", str(out), "--replica", "all", "--episodes", "6", "--deterministic",
                 "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    assert data["algo"] == algo and data["across_replicas"]["return"]["n"] == 2
