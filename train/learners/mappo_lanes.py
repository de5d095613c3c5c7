"""MAPPO's side of its lane processes (`lanes.py` has the processes and the shared memory): which
tensors the lanes share, a worker's answers to main's commands, and the env state of all lanes'
worlds in one env's layout for checkpoints. `MAPPO` takes these methods from `LaneProcesses`."""

from __future__ import annotations

import torch

from tirelay.env import BUFFER_DTYPES, RelayEnv, region_view
from tirelay.kernels.layout import Layout
from tirelay.train.learners.lanes import LaneWorkers, SharedBlock, dtype_name
from tirelay.train.learners.member_lanes import MemberLane, lane_slices
from tirelay.train.learners.ppo_data import Batch, Rollout

# worlds per replica below which `make_learner` keeps the lanes on threads: with fewer rows per call,
# torch's CPU matmul may round a row differently than in the whole batch (MKL here: up to 8 rows a call),
# and lane processes step the policy of their own worlds only
LANE_MIN_WORLDS = 16


def world_slices(Wr: int, lanes: int) -> list[tuple[int, int]]:
    """(j0, j1) of each lane's worlds of every replica: `lanes` contiguous slices of 0..Wr-1."""
    bounds = [0] + [int(c[-1]) + 1 for c in torch.tensor_split(torch.arange(Wr), lanes)]
    return list(zip(bounds, bounds[1:]))


class LaneProcesses:
    """MAPPO's lane-process methods (a mixin: the attributes are MAPPO's). Main (lane 0) builds the
    block and starts the workers (`_start_workers`); a worker adopts the block (`_adopt_block`) and
    answers `lane_command`."""

    _workers: LaneWorkers | None
    _full: RelayEnv | None

    def _block_specs(self) -> list[tuple[str, tuple[int, ...], str]]:
        """Every tensor the lanes share (lanes.SharedBlock): the rollout, the episode records, the
        training batch, the parameters, and per worker its rows, gradients and env state."""
        S, T, Wr, C, tc = self.S, self.T, self.Wr, self.n_critics, self.tc
        specs = [(f"ro.{f}", tuple(t.shape), dtype_name(t.dtype)) for f, t in self.ro.fields().items()]
        specs += [("done", tuple(self.done.shape), "bool"), ("ep_terms", tuple(self.ep_terms.shape), "float32")]
        specs += [(f"ep.{k}", tuple(v.shape), "float32") for k, v in self.ep.items()]
        Pa = self.actor.pop
        Ba = self.ro.obs[..., 0].numel() // Pa
        specs += [(f"batch.{f}", (Pa, Ba), "float32") for f in ("adv", "mask", "weight")]
        specs += [("batch.state", (S, T * Wr, self.env.state_dim), "float32"),
                  ("batch.ret", (S * C, T * Wr), "float32"), ("batch.v_old", (S * C, T * Wr), "float32"),
                  ("cnt", (Pa,), "float32"), ("params", (sum(p.numel() for p in self._params),), "float32")]
        rows_a, rows_c = -(-Ba // tc.minibatches), -(-T * Wr // tc.minibatches)  # the largest minibatch
        if self.member_ranges is not None:  # every epoch's shuffles, drawn by main
            specs += [("perm_a", (tc.epochs, Pa, Ba), "int64"), ("perm_c", (tc.epochs, S, T * Wr), "int64")]
        for k in range(1, self.lanes):
            j0, j1 = self.world_lanes[k]
            if self.member_ranges is None:
                specs += [(f"pa{k}", (Pa, rows_a), "int64"), (f"pc{k}", (S, rows_c), "int64"),
                          (f"grad{k}", (sum(p.numel() for p in self._params),), "float32"),
                          (f"has{k}", (len(self._params),), "bool")]
            else:  # its members' Adam moments, where main's checkpoints read them
                specs += [(f"moments{k}", (2 * sum(x.numel() for x in self._lane_slices(k, self._params)),),
                           "float32")]
            sizes = Layout(self.env_config, S * (j1 - j0)).sizes
            specs += [(f"env{k}.{b}", (n,), dtype_name(BUFFER_DTYPES[b])) for b, n in sizes.items()]
        return specs

    def _adopt_block(self, block: SharedBlock) -> None:
        """Use the block's tensors for the rollout, the episode records and the training batch; a
        worker's parameters become views of the block's (main writes them)."""
        self._block = block
        self.ro = Rollout(**{f: block[f"ro.{f}"] for f in self.ro.fields()})
        self.done, self.ep_terms = block["done"], block["ep_terms"]
        self.ep = {k: block[f"ep.{k}"] for k in self.ep}
        if self.member_ranges is None:
            self._grad_slots = {k: self._param_views(block[f"grad{k}"]) for k in range(1, self.lanes)}
        if self.lane > 0:
            for p, view in zip(self._params, self._param_views(block["params"])):
                p.data = view
            if self.member_ranges is not None:
                self._member_lane = MemberLane(self, *self.member_ranges[self.lane],
                                               moments=self._moment_slot(self.lane))
        Pa, D = self.actor.pop, self.ro.obs.shape[-1]
        self._shared_batch = Batch(
            obs=self.ro.obs.view(Pa, -1, D), act=self.ro.act.view(Pa, -1, self.A), logp=self.ro.logp.view(Pa, -1),
            adv=block["batch.adv"], mask=block["batch.mask"],
            weight=block["batch.weight"] if self.tc.eps_correction == "mixture" else None,
            state=block["batch.state"], ret=block["batch.ret"], v_old=block["batch.v_old"],
            explained=torch.zeros(self.S))

    def _param_views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        views, off = [], 0
        for p in self._params:
            views.append(flat[off:off + p.numel()].view(p.shape))
            off += p.numel()
        return views

    def _start_workers(self) -> None:
        block = SharedBlock(self._block_specs())
        self._adopt_block(block)
        self._publish_params()
        if self.member_ranges is not None:  # main's lane steps its members on the optimiser's own moments
            self.opt.init_state()
            self._member_lane = MemberLane(self, *self.member_ranges[0],
                                           moments=self._lane_slices(0, self._opt_moments()))
        setup = {"env_config": self.env_config.to_dict(), "tc": self.tc.to_dict(), "lanes": self.lanes}
        self._workers = LaneWorkers(self, self.lanes, setup, block)

    # ---------------------------------------------------------- lanes by member (member_lanes.py)
    def _lane_slices(self, k: int, tensors: list) -> list:
        """Lane k's members' slices of per-parameter tensors (member_lanes.lane_slices)."""
        return lane_slices(self, *self.member_ranges[k], tensors)

    def _moment_slot(self, k: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Worker k's Adam moments (exp_avg, exp_avg_sq) per parameter slice, views of its block slot."""
        shapes = [x.shape for x in self._lane_slices(k, self._params)]
        flat = self._block[f"moments{k}"]
        half = flat.numel() // 2
        views, off = [], 0
        for shape in shapes:
            n = torch.Size(shape).numel()
            views.append((flat[off:off + n].view(shape), flat[half + off:half + off + n].view(shape)))
            off += n
        return views

    def _member_epochs(self, b: "Batch", lrs: tuple[float, float]) -> dict[str, torch.Tensor]:
        """The PPO epochs with each lane on its own members: main draws every epoch's shuffles into the
        block, the lanes run them at once, main takes the workers' members' parameters back and
        puts the per-member diagnostics (sums over minibatches) together in member order."""
        tc, block = self.tc, self._block
        perms = [self._permutations(b.obs.shape[1], b.state.shape[1]) for _ in range(tc.epochs)]
        for e, (perm_c, perm_a) in enumerate(perms):
            block["perm_c"][e].copy_(perm_c)
            block["perm_a"][e].copy_(perm_a)
        steps = self.opt.flat_steps()
        for k in range(1, self.lanes):
            self._workers.send(k, {"cmd": "update", "lrs": list(lrs), "steps": steps})
        parts = [self._member_lane.update(b, perms, lrs, steps)]
        for k in range(1, self.lanes):
            reply = self._workers.receive(k)
            parts.append({name: torch.tensor(vals, dtype=torch.float32) for name, vals in reply["sums"].items()})
        self.opt.set_steps(float(self._member_lane.steps))  # every lane counted the same steps
        with torch.no_grad():  # the workers stepped their members in the block: into main's networks and optimiser
            shared = self._param_views(block["params"])
            moments = self._opt_moments()
            for k in range(1, self.lanes):
                for mine, theirs in zip(self._lane_slices(k, self._params), self._lane_slices(k, shared)):
                    mine.data.copy_(theirs)
                for (m, v), (ms, vs) in zip(self._lane_slices(k, moments), self._moment_slot(k)):
                    m.copy_(ms)
                    v.copy_(vs)
        # in one lane's key order; each value from the lanes with such members, in member order
        order = ("policy_loss", "value_loss", "approx_kl", "clip_frac", "actor_grad_norm", "critic_grad_norm")
        return {name: torch.cat([part[name] for part in parts if name in part]) for name in order}

    def _opt_moments(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(exp_avg, exp_avg_sq) of every parameter in the optimiser's state (views of its buffers)."""
        return [(st["exp_avg"], st["exp_avg_sq"]) for st in (self.opt.state[p] for p in self._params)]

    def _scatter_member_moments(self) -> None:
        """The optimiser's state (just loaded) into the workers' moment slots."""
        if self._workers is None or self.member_ranges is None:
            return
        self.opt.init_state()
        with torch.no_grad():
            for k in range(1, self.lanes):
                for (m, v), (ms, vs) in zip(self._lane_slices(k, self._opt_moments()), self._moment_slot(k)):
                    ms.copy_(m)
                    vs.copy_(v)

    def _publish_params(self) -> None:
        """The parameters into the block, where the workers' networks read them."""
        torch.cat([p.detach().reshape(-1) for p in self._params], out=self._block["params"])

    def _share_batch(self, b: "Batch") -> "Batch":
        """The training batch in the block's tensors (the rollout's fields are there already)."""
        sb = self._shared_batch
        for name in ("adv", "mask", "weight", "state", "ret", "v_old"):
            x = getattr(b, name)
            if x is not None:
                getattr(sb, name).copy_(x)
        return sb._replace(explained=b.explained)

    def _lane_result(self, k: int) -> tuple[list[torch.Tensor | None], dict]:
        """Worker k's part: its gradients (views of its slot, None where it had none) and diagnostics."""
        reply = self._workers.receive(k)
        has = self._block[f"has{k}"].tolist()
        grads = [view if h else None for view, h in zip(self._grad_slots[k], has)]
        diag = {name: torch.tensor(vals, dtype=torch.float32).view(shape)
                for name, (shape, vals) in reply["diag"].items()}
        return grads, diag

    def lane_command(self, cmd: str, msg: dict) -> dict:
        """A worker's answer to main's command (lanes.worker_main)."""
        if cmd == "collect":
            with torch.no_grad():
                return {"env_s": self._rollout(msg["eps"])}
        if cmd == "update":
            block = self._block
            perms = list(zip(block["perm_c"], block["perm_a"]))
            sums = self._member_lane.update(self._shared_batch, perms, tuple(msg["lrs"]), msg["steps"])
            return {"sums": {name: v.tolist() for name, v in sums.items()}}
        if cmd == "grads":
            k, block = self.lane, self._block
            grads, diag = self._part_grads(self._shared_batch, block[f"pa{k}"][:, :msg["ma"]],
                                           block[f"pc{k}"][:, :msg["mc"]], block["cnt"], msg["n_c"], False)
            for view, g in zip(self._grad_slots[k], grads):
                if g is not None:
                    view.copy_(g)
            block[f"has{k}"].copy_(torch.tensor([g is not None for g in grads]))
            return {"diag": {name: [list(v.shape), v.reshape(-1).tolist()] for name, v in diag.items()}}
        if cmd in ("save_env", "load_env"):
            slot = self._env_slot(self.lane)
            for name, v in self.env.world_regions().items():
                if cmd == "save_env":
                    slot[name].copy_(v)
                else:
                    v.copy_(slot[name])
            return {}
        raise ValueError(f"unknown lane command {cmd!r}")

    def _env_slot(self, k: int) -> dict[str, torch.Tensor]:
        """Worker k's env regions in the block, (S x its worlds, ...) views by name."""
        j0, j1 = self.world_lanes[k]
        layout = Layout(self.env_config, self.S * (j1 - j0))
        bufs = {b: self._block[f"env{k}.{b}"] for b in layout.sizes}
        return {name: region_view(layout, bufs, name) for name in layout.regions}

    def _env_state(self) -> dict:
        """The env's state dict, as one env of all S x Wr worlds would hold it (the lanes' worlds
        gathered region by region), so a checkpoint resumes with any number of lanes."""
        if self._workers is None:
            return self.env.state_dict()
        self._workers.call_all({"cmd": "save_env"})
        self._move_worlds(to_full=True)
        return self._full_env().state_dict()

    def _load_env_state(self, state: dict) -> None:
        if self._workers is None:
            self.env.load_state_dict(state)
            return
        self._full_env().load_state_dict(state)
        self._move_worlds(to_full=False)
        self._workers.call_all({"cmd": "load_env"})

    def _move_worlds(self, to_full: bool) -> None:
        """Every lane's worlds (main's env, the workers' env slots) into the env of all worlds, or
        back out of it, region by region."""
        lanes = [self.env.world_regions()] + [self._env_slot(k) for k in range(1, len(self.world_lanes))]
        for name, v in self._full_env().world_regions().items():
            whole = v.view(self.S, self.Wr, *v.shape[1:])
            for regions, (j0, j1) in zip(lanes, self.world_lanes):
                part = regions[name].view(self.S, j1 - j0, *v.shape[1:])
                if to_full:
                    whole[:, j0:j1].copy_(part)
                else:
                    part.copy_(whole[:, j0:j1])

    def _full_env(self) -> RelayEnv:
        """An env of all S x Wr worlds, never stepped: the layout that checkpoints hold."""
        if self._full is None:
            self._full = RelayEnv(self.env_config, self.S * self.Wr, seed=self.tc.seed_list)
        return self._full

    @property
    def own_world_share(self) -> float:
        """The share of the worlds this process steps in the rollout (1 but with lane processes)."""
        j0, j1 = self.world_lanes[self.lane]
        return (j1 - j0) / self.Wr

    def worker_cpu_seconds(self) -> float:
        return 0.0 if self._workers is None else self._workers.cpu_seconds()

    def close(self) -> None:
        """Stop the lane processes; the learner cannot iterate afterwards (it holds only its own
        worlds), but its networks, state dict and checkpoints stay usable."""
        if self._workers is not None:
            self._workers.close()
            self._workers = None
