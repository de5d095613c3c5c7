"""Checkpoints: written atomically at iteration boundaries, read with `weights_only=True` only.

A checkpoint holds the env and train configs, every replica's parameters, optimiser
state, value normaliser, random generators, counters and the simulator's state buffers,
so `--resume` continues a killed run exactly. `load_policy` turns one replica's actor
into a `policy(env) -> (W, N, A)` action function for evaluation and rendering.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch

from tirelay.config import RelayConfig
from tirelay.io import atomic_write_bytes
from tirelay.train.config import OFFPOLICY_ALGOS, TrainConfig
from tirelay.train.networks.models import make_actor
from tirelay.train.networks.actions import ActionMap
from tirelay.train.networks.nets import Actor, copy_members

FORMAT = "tirelay-train-checkpoint"
VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"


class CheckpointError(ValueError):
    """A checkpoint file that is missing, corrupt, foreign or incompatible."""


def save_checkpoint(path: Path, learner, extra: dict | None = None) -> None:
    """Write `learner`'s full state (and `extra`, plain values) to `path` atomically."""
    payload = {"format": FORMAT, "version": VERSION, "env_config": learner.env_config.to_dict(),
               "train_config": {k: v for k, v in learner.tc.to_dict().items()},
               "learner": learner.state_dict(), "extra": dict(extra or {})}
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


def resolve_checkpoint_path(path: str | Path) -> Path:
    """A checkpoint file, or a run folder holding `checkpoint.pt`."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_NAME
    if not p.exists():
        raise CheckpointError(f"checkpoint not found: {p}")
    return p


def load_checkpoint(path: str | Path) -> dict:
    """The checkpoint's payload; a clear CheckpointError for anything that is not one of ours."""
    p = resolve_checkpoint_path(path)
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for truncated/foreign files; its text is not ours to show
        with open(p, "rb") as f:
            zipped = f.read(4) == b"PK\x03\x04"  # torch.save writes a zip archive
        why = ("it holds Python objects that a safe load (weights_only=True) refuses, e.g. a whole pickled "
               "model" if zipped and "weights" in str(e).lower()
               else f"corrupt, truncated or not a torch file ({type(e).__name__})")
        raise CheckpointError(f"{p} is not a tirelay checkpoint: {why}; give the checkpoint.pt (or the run "
                              "folder) that `tirelay train` wrote") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        what = sorted(payload)[:8] if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{p} is a torch file but not a tirelay training checkpoint (found {what})")
    if payload.get("version") != VERSION:
        raise CheckpointError(f"{p} has checkpoint version {payload.get('version')}, this tirelay reads {VERSION}")
    for key in ("env_config", "train_config", "learner"):
        if key not in payload:
            raise CheckpointError(f"{p} is incomplete: no {key!r}")
    return payload


def configs_of(payload: dict) -> tuple[RelayConfig, TrainConfig]:
    try:
        return RelayConfig.from_dict(payload["env_config"]), TrainConfig.from_saved(payload["train_config"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint configs are invalid: {e}") from None


def current_obs(env) -> torch.Tensor:
    """The observation the env would hand a policy now: (W, N, obs_dim)."""
    return env.obs


class TrainedPolicy:
    """One replica's actors as a policy: `policy(env)` -> (W, N, A) float32 actions in env units
    (A = config.act_dim).

    Deterministic: the Gaussian means; otherwise samples (from its own generator). Only the
    observation is used (decentralised execution), so it runs with any NFZ count."""

    def __init__(self, actor: Actor, env_config: RelayConfig, deterministic: bool = True, seed: int = 0) -> None:
        self.actor = actor.eval()
        self.config = env_config
        self.deterministic = deterministic
        self.gen = torch.Generator().manual_seed(seed)
        self._to_env = None  # ActionMap of the env config last seen

    def _check(self, env) -> None:
        c = env.config
        if c.altitude_mode != self.config.altitude_mode:
            raise ValueError(f"policy was trained with altitude_mode={self.config.altitude_mode!r} "
                             f"({self.config.act_dim} action components); env has altitude_mode={c.altitude_mode!r} "
                             f"({c.act_dim})")
        if hasattr(self.actor, "for_env"):  # a set actor runs at any size: read this env's layout
            if (c.n_uavs, c.obs_dim) != (self.actor.n_agents, self.actor.obs_dim):
                self.actor.for_env(c)
            return
        if c.n_uavs != self.actor.n_agents or c.obs_dim != self.actor.obs_dim:
            raise ValueError(f"policy was trained for n_uavs={self.actor.n_agents}, obs_dim={self.actor.obs_dim} "
                             f"(n_ground={self.config.n_ground}, obs_nfz={self.config.obs_nfz}); env has "
                             f"n_uavs={c.n_uavs}, obs_dim={c.obs_dim} (n_ground={c.n_ground}, obs_nfz={c.obs_nfz}). "
                             "A fixed-size (mlp) policy runs only at its training sizes; train with --encoder set "
                             "for one that runs at any n_uavs and n_ground")

    @torch.no_grad()
    def __call__(self, env) -> torch.Tensor:
        self._check(env)
        obs = current_obs(env).to("cpu", torch.float32)
        W, N, D = obs.shape
        x = obs.transpose(0, 1)  # (N, W, D): member i (independent) or agent-major rows (shared)
        x = x.reshape(N, W, D) if not self.actor.shared else x.reshape(1, N * W, D)
        # every actor kind (MAPPO's Gaussian, MADDPG's, MASAC's) has mean() and sample()
        a = (self.actor.mean(x) if self.deterministic else self.actor.sample(x, self.gen)).view(N, W, -1)
        if self._to_env is None or self._to_env.cfg is not env.config:  # built once per env config
            self._to_env = ActionMap.of_actor(self.actor, env.config)
        act = self._to_env(a.transpose(0, 1), obs, env)
        return act.contiguous()


def replica_actor(payload: dict, replica: int) -> Actor:
    """Replica `replica`'s actor(s) as a one-replica Actor."""
    env_cfg, tc = configs_of(payload)
    if not 0 <= replica < tc.seeds:
        raise CheckpointError(f"replica {replica} is out of range: the checkpoint holds {tc.seeds} (0..{tc.seeds - 1})")
    if tc.algo in OFFPOLICY_ALGOS:  # MADDPG / MASAC tanh actors (their mean() is the deterministic action)
        from tirelay.train.algos import offpolicy_replica_actor

        try:
            return offpolicy_replica_actor(payload, env_cfg, tc, replica)
        except RuntimeError as e:
            raise CheckpointError(f"checkpoint actor does not match its config: {str(e).splitlines()[0]}") from None
    full = make_actor(tc.seeds, env_cfg, tc)
    try:
        full.load_state_dict(payload["learner"]["actor"])
    except RuntimeError as e:
        raise CheckpointError(f"checkpoint actor does not match its config: {str(e).splitlines()[0]}") from None
    one = make_actor(1, env_cfg, tc)
    k = 1 if tc.share_policy else env_cfg.n_uavs
    return copy_members(one, full, slice(replica * k, (replica + 1) * k))


def load_policy(path: str | Path, replica: int = 0, deterministic: bool = True,
                seed: int = 0) -> tuple[TrainedPolicy, RelayConfig]:
    """(policy, env config it was trained on) from a checkpoint file or run folder.
    `policy(env)` returns (W, N, A) actions in env units for the env's current observations."""
    payload = load_checkpoint(path)
    env_cfg, _ = configs_of(payload)
    return TrainedPolicy(replica_actor(payload, replica), env_cfg, deterministic, seed), env_cfg
