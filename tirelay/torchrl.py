"""TorchRL face of the batched RelayEnv (optional extra: pip install 'tirelay[torchrl]').

    from tirelay.torchrl import RelayTorchRLEnv
    env = RelayTorchRLEnv(RelayConfig(), num_worlds=1024, seed=0)
    td = env.rollout(200)                        # (1024, 200) of the layout below

`RelayTorchRLEnv` is a `torchrl.envs.EnvBase` with `batch_size=[W]` (one entry per world)
in the multi-agent layout TorchRL's MARL tutorials and BenchMARL use: one agent group
(default "agents") of N UAVs with its own entries, beside the global state:

    ("agents", "observation")  (W, N, obs_dim)  float32 in [-1, 1]   (a lost UAV's row is 0)
    ("agents", "action")       (W, N, A)        (a_x, a_y, a_p[, a_z]) in the config's box, A = act_dim
    ("agents", "reward")       (W, N, 1)        the team reward, the same for every UAV
    ("agents", "done" | "terminated" | "truncated")  (W, N, 1) bool: the world's episode end
    "state"                    (W, state_dim)   float32 in [0, 1], for centralised critics
    "done" | "terminated" | "truncated"          (W, 1) bool

A UAV lost mid-episode stays in the group (zero observation, ignored action) until its
world's episode ends, so the group's done flags are the world's, as in VMAS.

Autoreset: RelayEnv starts a world's next episode in the step that ends the last one. The
step's "next" entries hold the finished episode's final observation and state (what value
bootstrapping needs); the first observation of the new episode is returned by TorchRL's
partial reset (`_reset` with a "_reset" mask over the worlds that just finished), which
runs no kernel. A mask naming a running world is refused (worlds cannot be reset one by
one mid-episode); a reset without a mask resets every world.

Zero-copy: actions go to the kernels as the policy's tensor (no copy when it is a
contiguous float32 CPU tensor); the kernels write observations, state and rewards into the
env's own tensors, and each step hands TorchRL one copy of them (`copy_outputs=True`), since
TorchRL's rollouts keep every step's tensordict. `copy_outputs=False` hands out the env's
tensors themselves, valid until the next step, for loops that consume each step at once.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv


class RelayTorchRLEnv(EnvBase):
    """W relay worlds as one TorchRL env; see the module docstring for the layout."""

    def __init__(self, config: RelayConfig | None = None, num_worlds: int = 64, seed: int = 0,
                 group: str = "agents", copy_outputs: bool = True, device: str | torch.device = "cpu") -> None:
        if torch.device(device).type != "cpu":
            raise ValueError(f"RelayTorchRLEnv runs its Taichi kernels on the CPU; got device={device!r}")
        self._sim = RelayEnv(config, num_worlds, seed=seed)
        super().__init__(batch_size=torch.Size([self._sim.num_worlds]), device=device)
        self.config = cfg = self._sim.config
        self.group, self.copy_outputs = group, copy_outputs
        self._seed = int(seed)
        self._reseed = True  # the first reset uses the seed (set_seed changes it)
        W, N = self._sim.num_worlds, cfg.n_uavs
        self._pending = torch.zeros(W, dtype=torch.bool)  # worlds whose next episode began in the last step
        self._make_specs(W, N, cfg)

    # ------------------------------------------------------------------ specs
    def _make_specs(self, W: int, N: int, cfg: RelayConfig) -> None:
        g, A = self.group, cfg.act_dim
        low = torch.tensor(cfg.action_low, dtype=torch.float32).expand(W, N, A)
        high = torch.tensor(cfg.action_high, dtype=torch.float32).expand(W, N, A)
        self.observation_spec = Composite({
            g: Composite({"observation": Bounded(-1.0, 1.0, (W, N, cfg.obs_dim), dtype=torch.float32)},
                         shape=(W, N)),
            "state": Bounded(0.0, 1.0, (W, cfg.state_dim), dtype=torch.float32)}, shape=(W,))
        self.action_spec = Composite({g: Composite({"action": Bounded(low, high, (W, N, A), dtype=torch.float32)},
                                                   shape=(W, N))}, shape=(W,))
        self.reward_spec = Composite({g: Composite({"reward": Unbounded((W, N, 1), dtype=torch.float32)},
                                                   shape=(W, N))}, shape=(W,))
        flags = ("done", "terminated", "truncated")
        self.done_spec = Composite({
            **{k: Categorical(2, (W, 1), dtype=torch.bool) for k in flags},
            g: Composite({k: Categorical(2, (W, N, 1), dtype=torch.bool) for k in flags}, shape=(W, N))},
            shape=(W,))

    # ------------------------------------------------------------------ TorchRL hooks
    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._seed, self._reseed = int(seed), True

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        if mask is None or bool(mask.all()) and not bool(self._pending.all()):
            if self._reseed:
                obs, state = self._sim.reset(seed=self._seed)
                self._reseed = False
            else:
                obs, state = self._sim.reset()
            self._pending.zero_()
        else:
            running = mask & ~self._pending
            if bool(running.any()):
                worlds = running.nonzero().flatten().tolist()[:8]
                raise ValueError(f"RelayTorchRLEnv cannot reset running worlds {worlds} on their own: a world "
                                 "restarts in the step that ends its episode (reset the worlds that just "
                                 "finished, or all of them with no '_reset' mask)")
            obs, state = self._sim.obs, self._sim.state  # the new episodes began in the last step
            self._pending &= ~mask
        return self._pack(obs, state, None, torch.zeros(self.batch_size[0], dtype=torch.bool),
                          torch.zeros(self.batch_size[0], dtype=torch.bool))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((self.group, "action"))
        res = self._sim.step(action if action.dtype == torch.float32 else action.float())
        done = res.info["done"]
        obs, state = res.obs, res.state
        if bool(done.any()):  # the finished episodes' last observation, not the new episodes' first
            d = done.view(-1, 1, 1)
            obs = torch.where(d, res.info["final_obs"], obs)
            state = torch.where(done.view(-1, 1), res.info["final_state"], state)
        self._pending = done.clone()
        terminated = res.terminated.all(dim=1) & done
        truncated = res.truncated & done & ~terminated
        return self._pack(obs, state, res.reward, terminated, truncated)

    def _pack(self, obs, state, reward, terminated, truncated) -> TensorDict:
        W, N = self.batch_size[0], self.config.n_uavs
        if self.copy_outputs:
            obs, state = obs.clone(), state.clone()
        done = (terminated | truncated).view(W, 1)
        flags = {"done": done, "terminated": terminated.view(W, 1), "truncated": truncated.view(W, 1)}
        agents = {"observation": obs, **{k: v.view(W, 1, 1).expand(W, N, 1).clone() for k, v in flags.items()}}
        if reward is not None:
            agents["reward"] = reward.view(W, 1, 1).expand(W, N, 1).clone()
        return TensorDict({self.group: TensorDict(agents, batch_size=(W, N)), "state": state, **flags},
                          batch_size=(W,), device=self.device)

    def _reset_mask(self, tensordict: TensorDictBase | None) -> torch.Tensor | None:
        if tensordict is None:
            return None
        mask = tensordict.get("_reset", None)
        if mask is None:
            group_mask = tensordict.get((self.group, "_reset"), None)
            if group_mask is None:
                return None
            mask = group_mask.reshape(self.batch_size[0], -1).any(dim=1)
        return mask.reshape(self.batch_size[0]).bool()
