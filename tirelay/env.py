"""RelayEnv: W relay worlds stepped by Taichi kernels on torch tensors (zero-copy)."""

from __future__ import annotations

import math

import numpy as np
import torch

from tirelay.branching import check_copy, check_source_env
from tirelay.config import RelayConfig
from tirelay.kernels.launch import bind
from tirelay.kernels.layout import Layout
from tirelay.kernels.runtime import ensure_taichi
from tirelay.rng import world_seeds
from tirelay.types import FINAL_KEYS, TERM_NAMES, StepResult

# Below this many worlds one thread steps them all: a parallel launch costs ~120 us here.
SERIAL_BELOW = 32
# torch runs an elementwise op on one thread below this many elements (at::internal::GRAIN_SIZE)
TORCH_PARALLEL_GRAIN = 32768

_INFO_REGIONS = (*TERM_NAMES, "coverage", "connectivity", "energy_mah", "altitude_m", "live_uavs",
                 "nfz_violations", "p_ug", "p_uu", "link_ug", "link_uu", "p_los", "los_ug", "sinr_db",
                 "interference_limited", "limited_ug", "limited_uu", "covered", "done",
                 *FINAL_KEYS)


# the torch dtype of each of the layout's flat buffers (kernels/layout.py: `f`, `i`, `b`)
BUFFER_DTYPES = {"f": torch.float32, "i": torch.int32, "b": torch.uint8}


def region_view(layout: Layout, bufs: dict[str, torch.Tensor], name: str) -> torch.Tensor:
    """Region `name` of the flat buffers `bufs` laid out by `layout`: a (W, ...) view (bool for the
    byte buffer)."""
    buf, off, shape = layout.regions[name]
    n = layout.num_worlds * (int(np.prod(shape)) if shape else 1)
    t = bufs[buf][off:off + n].view(layout.num_worlds, *shape)
    return t.view(torch.bool) if buf == "b" else t


def check_action_shape(actions: torch.Tensor, num_worlds: int, n_uavs: int, act_dim: int = 3) -> None:
    want = (num_worlds, n_uavs, act_dim)
    if not isinstance(actions, torch.Tensor):
        raise TypeError(f"actions must be a torch.Tensor of shape {want}, got {type(actions).__name__}")
    if tuple(actions.shape) != want:
        hint = " (a_x, a_y, a_p, a_z: altitude_mode='action' adds a_z)" if act_dim == 4 else ""
        raise ValueError(f"actions must have shape (W, N, A) = {want}{hint}, got {tuple(actions.shape)}")


class NonFiniteActions(ValueError):
    """Actions with a NaN or inf (check_actions): the first culprit's `world`, `agent` and `value`."""

    def __init__(self, world: int, agent: int, values: list[float]) -> None:
        super().__init__(f"actions[{world}, {agent}] is not finite: {values} (world {world}, agent uav_{agent}); "
                         "pass finite values or set check_actions=False")
        self.world, self.agent = world, agent
        self.value = next(v for v in values if not math.isfinite(v))


def raise_non_finite(actions: torch.Tensor) -> None:
    """The error for a batch known to hold a non-finite value, naming the first culprit."""
    w, i = (~torch.isfinite(actions)).any(dim=2).nonzero()[0].tolist()
    raise NonFiniteActions(w, i, [float(v) for v in actions[w, i]])


class RelayEnv:
    """`num_worlds` independent relay worlds, stepped together.

    All returned tensors are views of buffers the env owns and **overwrites on the next
    `step`/`reset`**: clone what you keep. `step(actions)` takes a `(W, N, A)` float32
    tensor in the paper's units (a_x, a_y in [-0.1, 0.1], a_p in [0, 50] dBm by default,
    and a_z in [-1, 1] when `altitude_mode="action"`, A = config.act_dim; values outside
    are clipped).

    arch="cuda" with CUDA tensors is supported by the code but untested here (no GPU).
    """

    def __init__(self, config: RelayConfig | None = None, num_worlds: int = 1, seed: int | list[int] = 0,
                 arch: str = "cpu", first_world: int = 0) -> None:
        """`first_world` > 0 makes this env worlds first_world .. first_world + W/S - 1 of each of
        the S replicas of a larger batch (`tirelay.rng.world_seeds`): the same trajectories as those
        worlds there, so a batch can be stepped in slices (MAPPO's lane processes)."""
        if not isinstance(first_world, (int, np.integer)) or first_world < 0:
            raise ValueError(f"first_world must be an integer >= 0, got {first_world!r}")
        self.first_world = int(first_world)
        self.config = config = config if config is not None else RelayConfig()
        if not isinstance(config, RelayConfig):
            raise TypeError(f"config must be a RelayConfig, got {type(config).__name__}")
        if not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_worlds must be an integer >= 1, got {num_worlds!r}")
        self.num_worlds = W = int(num_worlds)
        self.arch = arch
        ensure_taichi(arch)
        from tirelay.kernels import world  # compiled lazily, after Taichi is initialised

        self._kernels = world
        self.device = torch.device("cuda" if arch == "cuda" else "cpu")
        self.layout = Layout(config, W)
        self._buf = {b: torch.zeros(n, dtype=BUFFER_DTYPES[b], device=self.device)
                     for b, n in self.layout.sizes.items()}
        # the int buffer opens with the parameters: int slots, then the float64 ones as int32 pairs
        params = np.concatenate([self.layout.int_params(), self.layout.float_params().view(np.int32)])
        self._buf["i"][:len(params)] = torch.from_numpy(params).to(self.device)
        self._flag = torch.zeros(1, dtype=torch.int32, device=self.device)
        self._serial = W < SERIAL_BELOW
        self._step_launch = bind(world.step_kernel, *self._args(), self._serial)
        self._reset_launch = bind(world.reset_kernel, *self._args(), self._serial)
        self.obs_dim, self.state_dim = config.obs_dim, config.state_dim
        self._views = {name: self._view(name) for name in self.layout.regions}
        self._act_np = self._views["act"].numpy() if self.device.type == "cpu" else None
        v = self._views
        self.info = {name: v[name] for name in _INFO_REGIONS}
        self.info["alive"] = v["alive_out"]
        self.info["power_dbm"] = v["power_out"]
        self.info["final_obs"] = v["final_obs"]
        self._result = StepResult(v["obs"], v["state"], v["reward"], v["terminated"], v["truncated"], self.info)
        self.seed = 0
        self.reset(seed=seed)

    def _view(self, name: str) -> torch.Tensor:
        return region_view(self.layout, self._buf, name)

    def world_regions(self) -> dict[str, torch.Tensor]:
        """Every per-world region of the simulator's buffers, (W, ...) views by name: what
        `state_dict` holds, world by world (to move worlds between envs of different sizes)."""
        return dict(self._views)

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | list[int] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reset every world. With a seed: episode counters restart at 0; without: +1.
        A list of S seeds makes S independent replicas (`tirelay.rng.world_seeds`).
        Returns (obs (W, N, obs_dim), state (W, state_dim)), reused buffers."""
        if seed is not None:
            seeds, ids = world_seeds(seed, self.num_worlds, self.first_world)
            self.seed = seed
            self._views["seed"].copy_(torch.from_numpy(seeds.view(np.int32)))
            self._views["world_id"].copy_(torch.from_numpy(ids))
            self._views["episode"].zero_()
        else:
            self._views["episode"].add_(1)
        self._reset_launch()
        return self._result.obs, self._result.state

    def step(self, actions: torch.Tensor) -> StepResult:
        """Advance every world one step; finished worlds reset in the same step."""
        self._take_actions(actions)
        self._step_launch()
        return self._result

    def _take_actions(self, actions: torch.Tensor) -> None:
        """Copy the actions (any float dtype and device) into the float buffer's `act` region,
        one kernel argument fewer than passing them (each costs launch time); check them."""
        check_action_shape(actions, self.num_worlds, self.config.n_uavs, self.config.act_dim)
        act = self._views["act"]
        if act.numel() < TORCH_PARALLEL_GRAIN:
            act.copy_(actions.detach())
            # numpy's isfinite on a view of the same memory: 1 µs where torch's takes 5 (small batches)
            finite = not self.config.check_actions or bool(np.isfinite(self._act_np).all() if self._act_np is not None
                                                           else torch.isfinite(act).all())
        else:  # in a kernel: a parallel torch op would leave OpenMP threads spinning against Taichi's
            actions = actions.detach().to(device=self.device, dtype=torch.float32).contiguous()
            self._kernels.take_actions(actions, self._buf["f"], self._buf["i"], self._flag)
            finite = not self.config.check_actions or self._flag[0].item() == 0
        if not finite:
            raise_non_finite(act)  # before any world moved

    def copy_worlds(self, src, dst, from_env: "RelayEnv | None" = None, same_randomness: bool = False) -> None:
        """Branch worlds: world slot `dst[j]` takes the full state of world `src[j]` of `from_env`
        (default: this env; another env must have the same config, any number of worlds).

        Everything a step reads is copied (positions, altitudes, batteries, alive flags, GPs and
        their velocities, zones, explore grid, last powers, step and episode counters, episode
        accumulators), and so are the current observation, state and last step's outputs, so a
        clone is its source as of this call. `same_randomness=False`: the clone keeps its slot's
        own random identity (its env's seed and its world index) and draws a future of its own;
        `True`: it takes its source's identity too and replays the source's future exactly under
        the same actions, across resets. `src` and `dst` are integer indices (lists, arrays or
        tensors) of equal length; each destination appears once; sources may repeat (K clones of
        one world) and may overlap the destinations (the copy reads the state before the call).
        """
        source = self if from_env is None else from_env
        if from_env is not None:
            check_source_env(self, from_env)
        s, d = check_copy(src, dst, source.num_worlds, self.num_worlds)
        if not len(d):
            return
        s_t, d_t = torch.from_numpy(s).to(self.device), torch.from_numpy(d).to(self.device)
        for name, view in self._views.items():
            if same_randomness or name not in _RANDOM_IDENTITY:
                view.index_copy_(0, d_t, source._views[name].index_select(0, s_t))

    def profile_step(self, actions: torch.Tensor, phases: int) -> None:
        """The step with only `phases` compiled in (a mask of `tirelay.kernels.world.PH_*`), for
        timing phases (`tirelay bench env --profile`): the result is not a valid step."""
        self._take_actions(actions)
        self._kernels.step_phases_kernel(*self._args(), self._serial, phases)

    def _args(self):
        b = self._buf
        return b["f"], b["i"], b["b"]

    # ------------------------------------------------------- state (views)
    @property
    def obs(self) -> torch.Tensor:
        """(W, N, obs_dim): the current observation (what the last reset/step returned)."""
        return self._result.obs

    @property
    def state(self) -> torch.Tensor:
        """(W, state_dim): the current global state."""
        return self._result.state

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything the simulator holds (copies), for exact checkpoints."""
        return {f"buf_{k}": v.clone() for k, v in self._buf.items()}  # seeds, counters included

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore `state_dict()` of an env with the same config and number of worlds (saved under this
        layout or an earlier one: a checkpoint from before a model extension still resumes)."""
        saved = {k: state.get(f"buf_{k}") for k in self._buf}
        if not all(s is not None and s.shape == v.shape and s.dtype == v.dtype for s, v in zip(saved.values(),
                                                                                                self._buf.values())):
            old = self._earlier_layout(saved)
            if old is not None:
                for name, view in self._views.items():  # the regions it lacks stay as this env has them
                    if name in old.regions:
                        view.copy_(region_view(old, saved, name))
                return
        for k, v in self._buf.items():
            saved = state.get(f"buf_{k}")
            if saved is None or saved.shape != v.shape or saved.dtype != v.dtype:
                raise ValueError(f"env state does not fit this env ({self.num_worlds} worlds of this config): "
                                 f"buffer {k!r} is {None if saved is None else tuple(saved.shape)}, "
                                 f"expected {tuple(v.shape)}")
        for k, v in self._buf.items():
            v.copy_(state[f"buf_{k}"])

    def _earlier_layout(self, saved: dict[str, torch.Tensor | None]) -> Layout | None:
        """The earlier layout version whose buffer sizes `saved` has, if any."""
        for version in range(self.layout.version - 1, 0, -1):
            old = Layout(self.config, self.num_worlds, version)
            if all(s is not None and s.dim() == 1 and s.numel() == old.sizes[k] and s.dtype == self._buf[k].dtype
                   for k, s in saved.items()):
                return old
        return None

    @property
    def action_low(self) -> torch.Tensor:
        return torch.tensor(self.config.action_low, dtype=torch.float32)

    @property
    def action_high(self) -> torch.Tensor:
        return torch.tensor(self.config.action_high, dtype=torch.float32)

    def __getattr__(self, name: str):
        # uav_pos, uav_alt, battery_mah, alive, power_dbm, gp_pos, gp_vel, gp_speed, nfz,
        # nfz_count, explore, t, episode: live views of the current state
        if name in _STATE_VIEWS and "_views" in self.__dict__:
            return self.__dict__["_views"][name]
        raise AttributeError(f"{type(self).__name__!r} has no attribute {name!r}")


# the regions every draw of a world is keyed by, beside its episode and step counters
_RANDOM_IDENTITY = ("seed", "world_id")

_STATE_VIEWS = ("uav_pos", "uav_alt", "battery_mah", "alive", "power_dbm", "gp_pos", "gp_vel", "gp_speed",
                "nfz", "nfz_count", "explore", "t", "episode")
