"""MAPPO and Mix-Greedy MAPPO on the batched RelayEnv: S independent replicas in one process.

One iteration = `collect()` (T env steps of every world, actions from the decentralised
actors, a share ε replaced by uniform box draws) then `update()` (centralised values,
GAE, PPO epochs over minibatches). Every tensor has the replica first; replicas meet
only in batched matmuls and in losses that are sums of per-replica means, so replica s
of a population trains exactly like a solo run with seed `seed + s`.

Layouts (S replicas, N UAVs, T steps, Wr worlds per replica, A = act_dim action components):
    agent data  (S, N, T, Wr, ...)   obs, actions, log-densities, alive, replaced
    world data  (S, T, Wr, ...)      state, reward, done, truncated, episode totals
The env's world w = s * Wr + j is world j of replica s (`tirelay.rng.world_seeds`).
"""

from __future__ import annotations

import contextlib
import time
from concurrent.futures import ThreadPoolExecutor

import torch

from tirelay.config import RelayConfig
from tirelay.env import RelayEnv
from tirelay.train.config import TrainConfig
from tirelay.train.learners.explore import behaviour_log_prob, replace_actions
from tirelay.train.networks.features import distance_potential, nfz_potential
from tirelay.train.learners.gae import gae, next_values_for
from tirelay.train.learners.lanes import LaneWorkers, SharedBlock
from tirelay.train.learners.mappo_lanes import LaneProcesses, world_slices
from tirelay.train.learners.member_lanes import MemberLane, member_split
from tirelay.train.learners.ppo_data import Batch, Rollout
from tirelay.train.learners.optim import ADAM_BETAS, FlatAdam
from tirelay.train.networks.actions import ActionMap
from tirelay.train.networks.models import make_actor, make_critic
from tirelay.train.networks.nets import Rows, gaussian_log_prob, take
from tirelay.train.networks.scripted import lanes_calls
from tirelay.train.learners.population import PopulationLearner
from tirelay.train.learners.ppo_heads import policy_head, value_head
from tirelay.train.learners.valuenorm import ValueNorm

# MAPPO's learning metrics of one iteration (metrics.csv columns after the episode ones)
LEARN_COLUMNS = ("eps", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "explained_var",
                 "actor_grad_norm", "critic_grad_norm")


class MAPPO(LaneProcesses, PopulationLearner):
    """S replicas of (Mix-Greedy) MAPPO with their env (S x worlds worlds)."""

    def __init__(self, env_config: RelayConfig, tc: TrainConfig, lanes: int = 1, processes: bool = False,
                 _worker: tuple[int, "SharedBlock"] | None = None) -> None:
        """lanes: parts each minibatch's gradient is split over (`_minibatch_grads`); 1 = one after
        the other, bit for bit as before lanes existed. processes: the lanes run in processes, each
        also stepping a slice of the worlds (lanes.py; the same bits as lanes on threads), else on
        threads of this process. `_worker` (lane, shared block): this object is that lane's worker."""
        if lanes < 1:
            raise ValueError(f"lanes must be >= 1, got {lanes}")
        self.S, self.Wr, self.N, self.T = S, Wr, N, T = tc.seeds, tc.worlds, env_config.n_uavs, tc.rollout_steps
        if processes and lanes > Wr:
            raise ValueError(f"{lanes} lane processes need at least as many worlds per replica, got worlds={Wr}")
        self.env_config, self.tc, self.lanes = env_config, tc, lanes
        self.processes = bool(processes) and lanes > 1
        self._pool: ThreadPoolExecutor | None = None
        self._workers: LaneWorkers | None = None
        self._full: RelayEnv | None = None  # an env of all worlds for checkpoints (lane processes)
        # worlds j0..j1-1 of every replica per rollout lane: all of them here unless lanes run in processes
        self.world_lanes = world_slices(Wr, lanes if self.processes else 1)
        self.lane = 0 if _worker is None else _worker[0]
        j0, j1 = self.world_lanes[self.lane]
        self.env = RelayEnv(env_config, S * (j1 - j0), seed=tc.seed_list, first_world=j0)
        D, Ds, self.A = self.env.obs_dim, self.env.state_dim, env_config.act_dim
        self.n_critics = N if tc.critic_per_agent else 1  # critics per replica
        self.gens = [torch.Generator().manual_seed(s) for s in tc.seed_list]
        self.actor = make_actor(S, env_config, tc)
        self.critic = make_critic(S, self.n_critics, env_config, tc)
        for s, g in enumerate(self.gens):  # each replica's parameters come from its own stream
            self.actor.init_replica(s, g)
            self.critic.init_replica(s, g)
        self._params = list(self.actor.parameters()) + list(self.critic.parameters())
        self.value_norm = ValueNorm(self.critic.pop, tc.value_norm_beta, enabled=tc.value_norm)
        self.iteration = 0
        self.env_steps = 0  # world-steps per replica so far
        self.action_map = ActionMap(env_config, tc.shield, tc.residual, tc.orbit)
        self.timings = {"env": 0.0, "policy": 0.0, "update": 0.0}

        self.ro = Rollout.zeros(S, N, T, Wr, D, Ds, self.A)
        self._episode_buffers()
        self.env_act = torch.zeros(S * (j1 - j0), N, self.A, dtype=torch.float32)
        # lane processes that each train their own members (member_lanes.py), else they split rows
        self.member_ranges = (member_split(self, lanes) if self.processes and tc.lane_split == "members"
                              else None)
        self._member_lane: MemberLane | None = None
        if _worker is not None:
            self._adopt_block(_worker[1])  # a worker: no optimiser, its parameters are main's
            return
        self.opt = FlatAdam([{"params": list(self.actor.parameters()), "lr": tc.lr},
                             {"params": list(self.critic.parameters()), "lr": tc.critic_lr}], eps=tc.adam_eps,
                             betas=ADAM_BETAS)
        if self.processes:
            self._start_workers()

    # ------------------------------------------------------------------ rollout
    def _std_view(self) -> torch.Tensor:
        """log_std broadcastable to (S, N, Wr, A)."""
        return self.actor.log_std.detach().view(self.S, -1, 1, self.A)

    @torch.no_grad()
    def collect(self) -> None:
        """T steps of every world into the buffers (actions from π, a share ε replaced); with lane
        processes each lane steps its own worlds meanwhile."""
        if self.processes and self._workers is None:  # close() stopped them
            raise RuntimeError("this learner's lane processes were closed (close()); build a new learner to train on")
        tc, T, Wr = self.tc, self.T, self.Wr
        ro = self.ro
        t0 = time.perf_counter()
        eps = [tc.epsilon(self.env_steps + t * Wr) for t in range(T)]
        ro.eps_t.copy_(torch.tensor(eps))
        for s, g in enumerate(self.gens):  # every random draw of replica s from its own generator
            torch.randn(ro.noise.shape[1:], generator=g, out=ro.noise[s])
            if max(eps) > 0:
                torch.rand(ro.coin.shape[1:], generator=g, out=ro.coin[s])
                torch.rand(ro.unif.shape[1:], generator=g, out=ro.unif[s])
        if self._workers is not None:
            self._publish_params()
            for k in range(1, len(self.world_lanes)):
                self._workers.send(k, {"cmd": "collect", "eps": eps})
        t_env = self._rollout(eps)
        if self._workers is not None:
            for k in range(1, len(self.world_lanes)):
                self._workers.receive(k)
        log_std = self._std_view()
        ro.logp.copy_(gaussian_log_prob(ro.act, ro.mean, log_std[:, :, None]))
        if tc.eps_correction == "mixture":
            ro.logb.copy_(behaviour_log_prob(ro.logp, ro.act, ro.eps_t.view(1, 1, T, 1)))
        self.env_steps += T * Wr
        self.timings["env"] += t_env
        self.timings["policy"] += time.perf_counter() - t0 - t_env

    def _rollout(self, eps: list[float]) -> float:
        """This lane's worlds through the T steps (the draws already in the buffers); returns the
        seconds spent in env.step."""
        S, N, T, A = self.S, self.N, self.T, self.A
        j0, j1 = self.world_lanes[self.lane]
        Wk = j1 - j0
        ro = self.ro.worlds(j0, j1) if Wk < self.Wr else self.ro
        std = self._std_view().exp()
        env, info = self.env, self.env.info
        obs_now = env.obs.view(S, Wk, N, -1).transpose(1, 2)  # (S, N, Wk, D) views of env buffers
        state_now = env.state.view(S, Wk, -1)
        alive_now = env.alive.view(S, Wk, N).transpose(1, 2)
        t_env = 0.0
        for t in range(T):
            obs = ro.obs[:, :, t]
            obs.copy_(obs_now)
            ro.state[:, t].copy_(state_now)
            ro.alive[:, :, t].copy_(alive_now)
            mean = self.actor.mean(obs.reshape(self.actor.pop, -1, obs.shape[-1])).view(S, N, Wk, A)
            a = mean + std * ro.noise[:, :, t]
            if eps[t] > 0:
                a, rep = replace_actions(a, ro.coin[:, :, t], ro.unif[:, :, t], eps[t])
                ro.replaced[:, :, t] = rep
            else:
                ro.replaced[:, :, t] = False
            ro.act[:, :, t] = a
            ro.mean[:, :, t] = mean  # the densities of all T steps after the loop: the same ops, fewer calls
            self.env_act.copy_(self.action_map(a.transpose(1, 2).reshape(S * Wk, N, A), env.obs, env))
            t1 = time.perf_counter()
            res = env.step(self.env_act)
            t_env += time.perf_counter() - t1
            ro.reward[:, t] = res.reward.view(S, Wk)
            ro.truncated[:, t] = res.truncated.view(S, Wk)
            ro.final_state[:, t] = info["final_state"].view(S, Wk, -1)
            self._record_episodes(t, (j0, j1))
        ro.state[:, T].copy_(state_now)
        return t_env

    # ------------------------------------------------------------------- update
    def _values(self, state: torch.Tensor) -> torch.Tensor:
        """state (S, ..., Ds) -> denormalised values (S, C, ...)."""
        S, C = self.S, self.n_critics  # C: critics per replica in this method
        lead = state.shape[1:-1]
        x = state.reshape(S, -1, state.shape[-1])
        if C > 1:
            x = x[:, None].expand(S, C, *x.shape[1:]).reshape(S * C, x.shape[1], x.shape[2])
        v = self.value_norm.denormalize(self.critic(x))
        return v.view(S, C, *lead)

    def _shaped_reward(self) -> torch.Tensor:
        """(S, T, Wr) rewards the critic and the advantages see: the env's, plus the potential-based
        term γ Φ(s') - Φ(s) with Φ = shaping x `distance_potential` + shaping_nfz x `nfz_potential`
        (Ng et al. 1999: it leaves the optimal policy unchanged). s' is the final state where an
        episode ended, Φ = 0 after termination."""
        tc, cfg, ro = self.tc, self.env_config, self.ro
        if tc.shaping == 0.0 and tc.shaping_nfz == 0.0:
            return ro.reward

        def potential(state: torch.Tensor) -> torch.Tensor:
            phi = torch.zeros(state.shape[:-1])
            if tc.shaping:
                phi = phi + tc.shaping * distance_potential(state, cfg)
            if tc.shaping_nfz:
                phi = phi + tc.shaping_nfz * nfz_potential(state, cfg)
            return phi

        T = self.T
        phi = potential(ro.state)  # (S, T+1, Wr)
        ended = self.done & ~ro.truncated
        nxt = next_values_for(phi[:, :T], phi[:, T], potential(ro.final_state), ro.truncated, ended)
        return ro.reward + tc.gamma * nxt - phi[:, :T]

    def _training_batch(self) -> "Batch":
        """Values, GAE, ValueNorm and advantage normalisation: the data the PPO epochs read."""
        tc, S, N, T, Wr, C = self.tc, self.S, self.N, self.T, self.Wr, self.n_critics
        ro = self.ro
        values = self._values(ro.state)  # (S, C, T+1, Wr)
        final_values = torch.zeros(S, C, T, Wr)
        ts = ro.truncated.any(2).any(0).nonzero()[:, 0]  # steps where some world was truncated
        if len(ts):
            final_values[:, :, ts] = self._values(ro.final_state[:, ts])
        trunc, done = ro.truncated[:, None], self.done[:, None]
        nxt = next_values_for(values[:, :, :T], values[:, :, T], final_values, trunc, done & ~trunc)
        adv, ret = gae(self._shaped_reward()[:, None], values[:, :, :T], nxt, done, tc.gamma, tc.gae_lambda)
        v_old = values[:, :, :T]
        explained = 1 - (ret - v_old).flatten(1).var(1) / ret.flatten(1).var(1).clamp_min(1e-8)
        self.value_norm.update(ret.reshape(S * C, -1))

        # actor samples per member p: independent (S*N, T*Wr), shared (S, N*T*Wr), agent-major
        Pa = self.actor.pop
        adv_a = adv.expand(S, N, T, Wr).reshape(Pa, -1)
        mask = ro.alive & ~ro.replaced if tc.eps_correction == "drop" else ro.alive
        mask = mask.reshape(Pa, -1).float()
        if tc.norm_adv:
            cnt = mask.sum(1, keepdim=True).clamp_min(1.0)
            mu = (adv_a * mask).sum(1, keepdim=True) / cnt
            var = (((adv_a - mu) ** 2) * mask).sum(1, keepdim=True) / cnt
            adv_a = (adv_a - mu) / (var.sqrt() + 1e-8)
        weight = (ro.logp - ro.logb).exp().reshape(Pa, -1) if tc.eps_correction == "mixture" else None
        return Batch(obs=ro.obs.view(Pa, -1, ro.obs.shape[-1]), act=ro.act.view(Pa, -1, self.A),
                     logp=ro.logp.view(Pa, -1), adv=adv_a, mask=mask, weight=weight,
                     state=ro.state[:, :T].reshape(S, T * Wr, -1).contiguous(),  # one copy, not one per minibatch
                     ret=self.value_norm.normalize(ret.reshape(S * C, -1)),
                     v_old=self.value_norm.normalize(v_old.reshape(S * C, -1)), explained=explained)

    def _loss(self, b: "Batch", mb_a: torch.Tensor, mb_c: torch.Tensor, cnt: torch.Tensor, n_c: int,
              entropy: bool, actor=None, critic=None) -> tuple[torch.Tensor, dict]:
        """A minibatch's loss, or a part's share of it: the sum over members of per-member mean losses
        on actor rows mb_a (P_a, m) and critic rows mb_c (S, m'), with the means over the whole minibatch
        (cnt (P_a,) alive actor samples, n_c critic rows), so the parts' losses add up to the minibatch's;
        the entropy bonus with `entropy`. Returns the loss and the per-member diagnostics. `actor` and
        `critic` (a member lane's, member_lanes.py): networks of some members, `b` and the rows theirs;
        either may be None (no such members), else the learner's own."""
        tc = self.tc
        actor, critic = (self.actor, self.critic) if actor is None and critic is None else (actor, critic)
        loss, diag = torch.zeros(()), {}
        if actor is not None:
            rows = Rows(mb_a, b.obs.shape[1])  # every actor tensor's rows: one flat index, one call
            fields = [b.mask, b.act, b.obs, b.logp, b.adv] + ([] if b.weight is None else [b.weight])
            m, act, obs, logp_old, adv, *weight = rows.many(*fields)
            weight = weight[0] if weight else None
            agent = (mb_a // (self.T * self.Wr)) if actor.shared else None
            loss, policy_loss, approx_kl, clip_frac = policy_head(
                act, actor.mean(obs, agent), actor.log_std, logp_old, adv, m, weight, cnt, tc.clip,
                tc.ent_coef, entropy)
            diag = {"policy_loss": policy_loss, "approx_kl": approx_kl, "clip_frac": clip_frac}
        if critic is None:
            return loss, diag

        C = self.n_critics
        rows_c = Rows(mb_c, b.state.shape[1])
        x = rows_c(b.state)
        # the C critics of a replica see the same rows
        rows_v = rows_c if C == 1 else Rows(mb_c.repeat_interleave(C, 0), b.state.shape[1])
        if C > 1:
            x = x[:, None].expand(-1, C, -1, -1).reshape(-1, x.shape[1], x.shape[2])
        v = critic(x)
        if tc.value_clip > 0:
            R, vo = rows_v.many(b.ret, b.v_old)
        else:
            R, vo = rows_v(b.ret), None
        value_loss = value_head(v, R, vo, tc.value_clip, n_c)
        diag["value_loss"] = value_loss.detach()
        diag = {k: diag[k] for k in ("policy_loss", "value_loss", "approx_kl", "clip_frac") if k in diag}
        return loss + value_loss.sum(), diag

    def _minibatch_grads(self, b: "Batch", mb_a: torch.Tensor, mb_c: torch.Tensor, cnt: torch.Tensor | None = None
                         ) -> dict:
        """The minibatch's gradients into the parameters' .grad (cleared before), and its diagnostics;
        `cnt` (P_a,): its alive actor samples (`_alive_counts`), counted here when not given.

        With lanes > 1 its rows are split into `lanes` parts whose gradients are computed at once
        on as many threads (one torch thread each, no fork and join per op) and summed in part order:
        the same loss, summed in another order, and the same bits from run to run."""
        cnt = self._alive_counts(b, [mb_a])[0] if cnt is None else cnt
        n_c = mb_c.shape[1]
        if self.lanes == 1:
            loss, diag = self._loss(b, mb_a, mb_c, cnt, n_c, entropy=True)
            loss.backward()
            return diag
        parts = list(zip(torch.tensor_split(mb_a, self.lanes, dim=1), torch.tensor_split(mb_c, self.lanes, dim=1)))
        if self._workers is not None:  # lane k's rows into its slot of the shared block, then its part there
            self._block["cnt"].copy_(cnt)
            for k, (pa, pc) in enumerate(parts[1:], 1):
                self._block[f"pa{k}"][:, :pa.shape[1]].copy_(pa)
                self._block[f"pc{k}"][:, :pc.shape[1]].copy_(pc)
                self._workers.send(k, {"cmd": "grads", "ma": pa.shape[1], "mc": pc.shape[1], "n_c": n_c})
            grads, diag = self._part_grads(b, *parts[0], cnt, n_c, True)
            results = [self._lane_result(k) for k in range(1, self.lanes)]
        else:
            others = [self._lane_pool().submit(self._part_grads, b, pa, pc, cnt, n_c, False) for pa, pc in parts[1:]]
            grads, diag = self._part_grads(b, *parts[0], cnt, n_c, True)
            results = [other.result() for other in others]
        for more, d in results[:-1]:
            grads = [g if h is None else (h if g is None else g + h) for g, h in zip(grads, more)]
            diag = {k: v + d[k] for k, v in diag.items()}
        more, d = results[-1]
        diag = {k: v + d[k] for k, v in diag.items()}
        # the last sum straight into the optimiser's flat gradient buffer (optim.FlatAdam)
        for p, view, g, h in zip(self._params, self.opt.grad_views(0) + self.opt.grad_views(1), grads, more):
            if g is not None and h is not None:
                p.grad = torch.add(g, h, out=view)
            else:
                p.grad = g if h is None else h
        return diag

    def _part_grads(self, b: "Batch", mb_a: torch.Tensor, mb_c: torch.Tensor, cnt: torch.Tensor, n_c: int,
                    entropy: bool) -> tuple[list[torch.Tensor | None], dict]:
        # thread lanes: the forward in a few TorchScript calls, each without the GIL (scripted.py); lane
        # processes have no other thread in their process to wait for
        with contextlib.nullcontext() if self.processes else lanes_calls():
            loss, diag = self._loss(b, mb_a, mb_c, cnt, n_c, entropy)
        return list(torch.autograd.grad(loss, self._params, allow_unused=True)), diag

    def _lane_pool(self) -> ThreadPoolExecutor:
        if self._pool is None:
            threads = torch.get_num_threads()
            self._pool = ThreadPoolExecutor(self.lanes - 1, thread_name_prefix="tirelay-lane",
                                            initializer=torch.set_num_threads, initargs=(threads,))
        return self._pool

    def update(self) -> dict[str, torch.Tensor]:
        """GAE and PPO epochs on the collected rollout; (S,) diagnostics."""
        t0 = time.perf_counter()
        tc = self.tc
        with torch.no_grad():
            b = self._training_batch()
            if self._workers is not None:
                b = self._share_batch(b)
        frac = self._lr_frac()
        self.opt.param_groups[0]["lr"] = tc.lr * frac
        self.opt.param_groups[1]["lr"] = tc.critic_lr * frac
        if self._member_lane is not None:  # lane processes, each on its own members (member_lanes.py)
            sums = self._member_epochs(b, (tc.lr * frac, tc.critic_lr * frac))
        else:
            sums = self._epochs(b)
        n_mb = tc.epochs * tc.minibatches
        self.iteration += 1
        out = {k: self._per_replica(v / n_mb) for k, v in sums.items()}
        out["entropy"] = self._per_replica(self.actor.entropy().detach())
        out["explained_var"] = b.explained
        out["eps"] = self.ro.eps_t[-1].expand(self.S).clone()
        self.timings["update"] += time.perf_counter() - t0
        return out

    def _epochs(self, b: "Batch") -> dict[str, torch.Tensor]:
        """The PPO epochs, every member in every minibatch (its gradient in lanes of rows where there
        are lanes); the diagnostics' sums over the minibatches."""
        tc = self.tc
        sums: dict[str, torch.Tensor] = {}
        for _ in range(tc.epochs):
            perm_c, perm_a = self._permutations(b.obs.shape[1], b.state.shape[1])
            mbs_a = torch.tensor_split(perm_a, tc.minibatches, dim=1)
            for mb_c, mb_a, cnt in zip(torch.tensor_split(perm_c, tc.minibatches, dim=1), mbs_a,
                                       self._alive_counts(b, mbs_a)):
                self.opt.zero_grad(set_to_none=True)
                diag = self._minibatch_grads(b, mb_a, mb_c, cnt)
                # per member, as nets.clip_grad_norm_per_member, on the flat gradients
                diag["actor_grad_norm"] = self.opt.clip_group(0, tc.max_grad_norm)
                diag["critic_grad_norm"] = self.opt.clip_group(1, tc.max_grad_norm)
                self.opt.step()
                if self._workers is not None:
                    self._publish_params()
                for k, v in diag.items():
                    sums[k] = sums[k] + v if k in sums else v.clone()
        return sums

    def _alive_counts(self, b: "Batch", mbs_a: list[torch.Tensor] | tuple[torch.Tensor, ...]) -> list[torch.Tensor]:
        """(P_a,) alive actor samples of each minibatch (at least 1), one gather for all of them: the
        counts are whole numbers, so they are the same bits however the mask's entries are summed."""
        alive = take(b.mask, torch.cat(list(mbs_a), 1))
        return [part.sum(1).clamp_min(1.0) for part in torch.split(alive, [mb.shape[1] for mb in mbs_a], 1)]

    def _permutations(self, Ba: int, Bc: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-replica shuffles (each from the replica's generator): critic (S, Bc), actors (P_a, Ba)."""
        perm_c, perm_a = [], []
        for g in self.gens:
            pc = torch.randperm(Bc, generator=g)
            perm_c.append(pc)
            perm_a.append(torch.randperm(Ba, generator=g) if Ba != Bc else pc)
        perm_c, perm_a = torch.stack(perm_c), torch.stack(perm_a)
        if not self.actor.shared:  # N actors of a replica see the same world-steps
            perm_a = perm_a.repeat_interleave(self.N, 0)
        return perm_c, perm_a

    # ---------------------------------------------------------------- metrics
    def iterate(self) -> dict[str, torch.Tensor]:
        """One collect + update; (S,) per-replica metrics (episode ones and learning ones)."""
        self.collect()
        out = self.episode_metrics()
        out.update(self.update())
        return out

    def watched(self) -> dict[str, list[torch.Tensor]]:
        return {"actor": list(self.actor.parameters()), "critic": list(self.critic.parameters())}

    # ------------------------------------------------------------- state dict
    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "optimizer": self.opt.state_dict(), "value_norm": self.value_norm.state_dict(),
                "generators": [g.get_state() for g in self.gens], "iteration": self.iteration,
                "env_steps": self.env_steps, "env": self._env_state()}

    def load_state_dict(self, d: dict) -> None:
        self.actor.load_state_dict(d["actor"])
        self.critic.load_state_dict(d["critic"])
        self.opt.load_state_dict(d["optimizer"])
        self._scatter_member_moments()
        self.value_norm.load_state_dict(d["value_norm"])
        for g, st in zip(self.gens, d["generators"], strict=True):
            g.set_state(st)
        self.iteration, self.env_steps = int(d["iteration"]), int(d["env_steps"])
        self._load_env_state(d["env"])
