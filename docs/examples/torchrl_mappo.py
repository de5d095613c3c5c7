"""MAPPO with TorchRL's own pieces on tirelay's batched env (or on a VMAS scenario, to compare).

    python docs/examples/torchrl_mappo.py --iterations 10                     # tirelay, default world
    python docs/examples/torchrl_mappo.py --env vmas:navigation --iterations 10   # pip install vmas

The pieces are TorchRL's: a `Collector` steps all worlds at once, `MultiAgentMLP` gives a
shared decentralised actor (TanhNormal over each UAV's action box) and a centralised critic
over all UAVs' observations, `ClipPPOLoss` with GAE trains them. Nothing here is
tirelay-specific beyond `make_env`: the same loop runs on VMAS through TorchRL's `VmasEnv`,
which is how docs/torchrl.md compares frames per second.
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

GROUP = "agents"


def make_env(name: str, worlds: int, seed: int, max_steps: int):
    if name == "tirelay":
        from tirelay.config import RelayConfig
        from tirelay.torchrl import RelayTorchRLEnv

        return RelayTorchRLEnv(RelayConfig(max_steps=max_steps), num_worlds=worlds, seed=seed)
    if name.startswith("vmas:"):
        from torchrl.envs.libs.vmas import VmasEnv

        return VmasEnv(scenario=name.split(":", 1)[1], num_envs=worlds, continuous_actions=True,
                       max_steps=max_steps, seed=seed)
    raise ValueError(f"--env must be 'tirelay' or 'vmas:SCENARIO', got {name!r}")


def build(env, hidden: int = 64):
    """(policy, critic) for the env's agent group."""
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    n_agents = env.observation_spec[GROUP, "observation"].shape[-2]
    act_spec = env.full_action_spec[GROUP, "action"]
    act_dim = act_spec.shape[-1]
    actor_net = nn.Sequential(
        MultiAgentMLP(obs_dim, 2 * act_dim, n_agents, centralized=False, share_params=True, depth=2,
                      num_cells=hidden, activation_class=nn.Tanh),
        NormalParamExtractor())
    policy = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        spec=act_spec, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": act_spec.space.low.flatten(0, -3)[0],  # (n_agents, act_dim): the box of
                             "high": act_spec.space.high.flatten(0, -3)[0]},  # one world, for any batch
        return_log_prob=True)
    critic = TensorDictModule(
        MultiAgentMLP(obs_dim, 1, n_agents, centralized=True, share_params=True, depth=2, num_cells=hidden,
                      activation_class=nn.Tanh),
        in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return policy, critic


def agent_flags(data) -> None:
    """Give the agent group the world's done/terminated where the env keeps them at the root only (VMAS)."""
    n = data.get(("next", GROUP, "reward")).shape[-2]
    for key in ("done", "terminated"):
        if ("next", GROUP, key) not in data.keys(True):
            flag = data.get(("next", key))
            data.set(("next", GROUP, key), flag.unsqueeze(-1).expand(*flag.shape[:-1], n, 1))


def train(env_name: str = "tirelay", iterations: int = 10, worlds: int = 256, steps: int = 32, epochs: int = 4,
          minibatches: int = 4, lr: float = 3e-4, seed: int = 0, max_steps: int = 200, log=print) -> dict:
    """MAPPO for `iterations` collector batches of worlds x steps frames; the per-iteration numbers."""
    torch.manual_seed(seed)
    env = make_env(env_name, worlds, seed, max_steps)
    policy, critic = build(env)
    frames = worlds * steps
    try:  # torchrl >= 0.12 would register the policy's transforms on the env; ours has none to register
        collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames * iterations,
                              auto_register_policy_transforms=False)
    except TypeError:  # torchrl 0.11 (the version BenchMARL 1.5 allows) has no such option
        collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames * iterations)
    loss = ClipPPOLoss(policy, critic, clip_epsilon=0.2, entropy_coeff=1e-4, normalize_advantage=False)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), value=(GROUP, "state_value"),
                  sample_log_prob=(GROUP, "action_log_prob"), done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(),
                          batch_size=frames // minibatches)
    opt = torch.optim.Adam(loss.parameters(), lr)
    history = []
    t_start = time.perf_counter()
    for i, data in enumerate(collector):
        t_collected = time.perf_counter()
        agent_flags(data)
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.extend(data.reshape(-1))
        for _ in range(epochs * minibatches):
            parts = loss(buffer.sample())
            total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
            opt.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            opt.step()
        collector.update_policy_weights_()
        now = time.perf_counter()
        reward = data.get(("next", GROUP, "reward")).mean().item()
        history.append({"iteration": i, "frames": (i + 1) * frames, "reward_per_step": reward,
                        "loss": total.item(), "frames_per_s": frames / (now - t_start),
                        "collect_s": t_collected - t_start, "update_s": now - t_collected})
        log(f"iteration {i}: reward/step {reward:.3f}, loss {total.item():.3f}, "
            f"{frames / (now - t_start):,.0f} frames/s")
        t_start = time.perf_counter()
    collector.shutdown()
    spec = env.observation_spec[GROUP, "observation"].shape
    return {"env": env_name, "worlds": worlds, "steps": steps, "agents": spec[-2], "obs_dim": spec[-1],
            "history": history, "modules": (policy, critic)}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description="MAPPO with TorchRL's ClipPPOLoss on tirelay (or a VMAS scenario).")
    p.add_argument("--env", default="tirelay", help="'tirelay' or 'vmas:SCENARIO' (default tirelay)")
    p.add_argument("--iterations", type=int, default=10, help="collector batches (default 10)")
    p.add_argument("--worlds", type=int, default=256, help="worlds (VMAS: envs) stepped together (default 256)")
    p.add_argument("--steps", type=int, default=32, help="steps per world per batch (default 32)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    out = train(a.env, a.iterations, a.worlds, a.steps)
    timed = out["history"][1:] or out["history"]  # the first iteration compiles and warms up

    def median(key):
        return sorted(h[key] for h in timed)[len(timed) // 2]

    print(f"{a.env} ({out['agents']} agents, obs {out['obs_dim']}): median {median('frames_per_s'):,.0f} frames/s "
          f"over iterations 2..{a.iterations}; collect {median('collect_s'):.2f} s, update {median('update_s'):.2f} s "
          "per iteration")
