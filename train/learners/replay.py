"""Replay buffer for the off-policy baselines: one ring of transitions per replica, in torch tensors.

Every env step writes the transitions of all worlds at once: replica s's Wr worlds go to
the next Wr slots of ring s (the rings advance together, since every replica steps the
same number of worlds). Sampling draws uniform indices among the written slots with each
replica's own generator and gathers them in one `index_select` per field, so replica s
of a population samples exactly what a solo run with its seed would.

A transition of world w at step t (S replicas, N UAVs, R ring slots per replica, A = act_dim):
    obs         (S, R, N, D)   observations the actors saw
    state       (S, R, Ds)     global state the critics see
    action      (S, R, N, A)   joint action in the normalised box [-1, 1]^A
    reward      (S, R)         team reward
    next_obs    (S, R, N, D)   observation after the step; for a world that finished, the
    next_state  (S, R, Ds)     finished episode's last ones (final_obs / final_state), not
                               the autoreset episode's first
    terminated  (S, R, N)      UAV dead after the step (the env's per-UAV `terminated`)
    alive       (S, R, N)      UAV alive when the step began (it acted)
    truncated   (S, R)         the world hit max_steps; not a termination (bootstrap through it)
"""

from __future__ import annotations

import torch

from tirelay.train.networks.nets import Rows

FIELDS = ("obs", "state", "action", "reward", "next_obs", "next_state", "terminated", "alive", "truncated")


class ReplayBuffer:
    """S rings of `capacity` transitions each; `add` writes Wr worlds per ring, `sample` B per ring."""

    def __init__(self, seeds: int, capacity: int, worlds: int, n_agents: int, obs_dim: int, state_dim: int,
                 act_dim: int = 3) -> None:
        if capacity < worlds:
            raise ValueError(f"buffer_size={capacity} is smaller than one env step of a replica's {worlds} "
                             "worlds; use buffer_size >= worlds")
        self.S, self.R, self.Wr, self.N = S, R, _, N = seeds, capacity, worlds, n_agents
        f32 = dict(dtype=torch.float32)
        self.data = {
            "obs": torch.zeros(S, R, N, obs_dim, **f32),
            "state": torch.zeros(S, R, state_dim, **f32),
            "action": torch.zeros(S, R, N, act_dim, **f32),
            "reward": torch.zeros(S, R, **f32),
            "next_obs": torch.zeros(S, R, N, obs_dim, **f32),
            "next_state": torch.zeros(S, R, state_dim, **f32),
            "terminated": torch.zeros(S, R, N, dtype=torch.bool),
            "alive": torch.zeros(S, R, N, dtype=torch.bool),
            "truncated": torch.zeros(S, R, dtype=torch.bool),
        }
        self.pos = 0  # next slot to write (the same in every ring)
        self.size = 0  # written slots per ring, at most R

    def add(self, **batch: torch.Tensor) -> None:
        """Write one env step: each field shaped (S, Wr, ...) as in the class docstring (copied)."""
        missing = sorted(set(FIELDS) - set(batch))
        unknown = sorted(set(batch) - set(FIELDS))
        if missing or unknown:
            raise ValueError(f"ReplayBuffer.add needs exactly {FIELDS}; missing {missing}, unknown {unknown}")
        pos, Wr, R = self.pos, self.Wr, self.R
        head = min(Wr, R - pos)  # slots before the ring wraps
        for k, v in batch.items():
            dst = self.data[k]
            v = v.reshape(dst.shape[0], Wr, *dst.shape[2:])
            dst[:, pos:pos + head].copy_(v[:, :head])
            if head < Wr:
                dst[:, :Wr - head].copy_(v[:, head:])
        self.pos = (self.pos + self.Wr) % self.R
        self.size = min(self.size + self.Wr, self.R)

    def sample_indices(self, batch_size: int, gens: list[torch.Generator]) -> torch.Tensor:
        """(S, B) slot indices, uniform over the written slots, replica s drawn from gens[s]."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return torch.stack([torch.randint(0, self.size, (batch_size,), generator=g) for g in gens])

    def gather(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """The transitions at (S, B) slot indices: each field (S, B, ...)."""
        rows = Rows(idx, self.R)  # one flat index for every field, one call for all of them
        return dict(zip(self.data, rows.many(*self.data.values())))

    def sample(self, batch_size: int, gens: list[torch.Generator]) -> dict[str, torch.Tensor]:
        """B uniform transitions per replica: each field (S, B, ...)."""
        return self.gather(self.sample_indices(batch_size, gens))

    # ------------------------------------------------------------- state dict
    def state_dict(self) -> dict:
        """Only the written slots (a half-full buffer checkpoints half the bytes)."""
        return {"pos": self.pos, "size": self.size, "data": {k: v[:, :self.size].clone() for k, v in self.data.items()}}

    def load_state_dict(self, d: dict) -> None:
        size = int(d["size"])
        for k, v in d["data"].items():
            if k not in self.data or tuple(v.shape[2:]) != tuple(self.data[k].shape[2:]) or v.shape[0] != self.S \
                    or size > self.R:
                raise ValueError(f"checkpoint replay field {k!r} has shape {tuple(v.shape)}, this run's buffer "
                                 f"holds {tuple(self.data[k].shape) if k in self.data else 'no such field'}")
            self.data[k][:, :size].copy_(v)
        self.pos, self.size = int(d["pos"]), size
