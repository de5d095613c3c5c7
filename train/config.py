"""TrainConfig: every knob of MAPPO / Mix-Greedy MAPPO, typed, documented, validated.

One source of truth: each field's docstring is its `--flag` help (`tirelay train --help`),
each flag sets exactly one field, and a run folder's `config.toml` holds the resolved
values under `[train]` next to the env's `[env]`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from tirelay.config import RelayConfig, need, read_toml, unknown_fields_error


OFFPOLICY_ALGOS = ("masac", "maddpg")  # replay-buffer baselines (train/learners/offpolicy.py, docs/baselines.md)
ALGOS = ("mixgreedy", "mappo", *OFFPOLICY_ALGOS)
EPS_CORRECTIONS = ("none", "mixture", "drop")
ACTIVATIONS = ("tanh", "relu")
TANHS = ("sigmoid", "torch")  # how a hidden tanh is computed (tirelay.train.networks.nets.activate_)
LANES_IN = ("processes", "threads")
LANE_SPLITS = ("members", "rows")  # what MAPPO's lane processes divide (train/learners/member_lanes.py)
FEATURES = ("raw", "rich")  # tirelay.train.networks.features
ENCODERS = ("mlp", "set")
PRETRAINS = ("none", "heuristic", "planner")  # tirelay.train.learners.pretrain  # tirelay.train.networks.nets, tirelay.train.networks.setnets
PAPER_EPS = 0.97  # the paper's best initial ε (§5, Fig. 10)


# Named recipes (`tirelay train --preset NAME`): TrainConfig fields under a config file and explicit flags.
# docs/strong-recipe.md has the measurements behind "strong"; "invariant" is the set encoder.
PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "strong": {"algo": "mappo", "features": "rich", "pretrain": "heuristic", "pretrain_rounds": 3,
               "log_std_init": -1.0, "lr": 1e-3, "critic_lr": 1e-3, "shield": True},
    "invariant": {"algo": "mappo", "encoder": "set"},
    # the planner's clone (docs/planner.md): behaviour cloning + DAgger with the planner as teacher, the
    # orbit and the shield; then PPO with little noise and a small step, which keeps the clone (more
    # noise or a larger step pulled it back to the heuristic's level)
    "taught": {"algo": "mappo", "features": "rich", "pretrain": "planner", "pretrain_rounds": 3,
               "teacher_candidates": 8, "teacher_horizon": 10, "orbit": True, "shield": True,
               "log_std_init": -2.5, "lr": 1e-4, "critic_lr": 1e-3},
}


@dataclass(frozen=True)
class TrainConfig:
    """One training run: S independent replicas of the same algorithm (see docs/training.md)."""

    # --- run ---
    algo: str = "mixgreedy"
    """'mixgreedy' (Mix-Greedy MAPPO, the paper's Algorithm 1), 'mappo' (the same with ε = 0), or the
    off-policy baselines 'masac' and 'maddpg' (docs/baselines.md)."""
    steps: int = 2_000_000
    """Training budget in world-steps per replica (one world advanced one step = 1)."""
    worlds: int = 256
    """Worlds stepped together per replica."""
    seeds: int = 1
    """S, independent replicas trained side by side in one process (own parameters, optimiser, RNG, worlds)."""
    seed: int = 0
    """Replica s uses seed + s for its worlds and its random draws; it reproduces a solo run with that seed."""

    # --- PPO ---
    rollout_steps: int = 32
    """T, env steps per world collected per iteration (an iteration = T x worlds world-steps per replica)."""
    epochs: int = 5
    """Passes over each iteration's samples."""
    minibatches: int = 2
    """Minibatches per epoch (per replica; each holds T x worlds / minibatches world-steps)."""
    lr: float = 5e-4
    """Adam learning rate of the actors."""
    critic_lr: float = 5e-4
    """Adam learning rate of the critics."""
    anneal_lr: bool = False
    """Decay both learning rates linearly to 0 over the budget."""
    adam_eps: float = 1e-5
    """Adam epsilon."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip: float = 0.2
    """PPO ratio clipping range."""
    value_clip: float = 0.2
    """Value clipping range around the rollout-time value, in normalised units; 0 turns value clipping off."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip, per network of each replica and agent (MAPPO's max_grad_norm)."""
    norm_adv: bool = True
    """Normalise advantages per replica and agent over the live samples of an iteration."""
    shaping: float = 0.0
    """Potential-based reward shaping for the learner only (metrics and evaluation use the env's reward):
    adds shaping x (γ Φ(s') - Φ(s)), Φ = R_dist's formula without its clip, so moving toward the GPs pays
    even where R_dist is flat at 0; it leaves the optimal policy unchanged (Ng et al. 1999)."""
    shaping_nfz: float = 0.0
    """Potential-based shaping toward the outside of no-fly zones (learner only, like shaping): Φ = -shaping_nfz x
    each live UAV's depth inside zones as a fraction of the radius (train/networks/features.py nfz_potential)."""
    value_norm: bool = True
    """Learn values of returns normalised by a running mean/std (MAPPO's ValueNorm)."""
    value_norm_beta: float = 0.99999
    """ValueNorm's running-average weight per update (one update per iteration)."""

    # --- networks ---
    hidden: int = 64
    """Hidden units per layer, actors and critics."""
    layers: int = 2
    """Hidden layers, actors and critics."""
    activation: str = "tanh"
    """Hidden activation: 'tanh' or 'relu'."""
    tanh: str = "sigmoid"
    """How the networks compute a hidden tanh: 'sigmoid' = 2 sigmoid(2x) - 1 (within 2e-7 of tanh, and about 4x
    cheaper than torch.tanh on CPUs where torch's vectorised tanh is slow, docs/engineering.md) or 'torch' =
    torch.tanh (bit for bit the runs of tirelay before 'sigmoid'; checkpoints and run folders saved then
    load with it)."""
    log_std_init: float = -0.5
    """Initial log standard deviation of the Gaussian actors, in the normalised action space [-1, 1]^act_dim."""
    encoder: str = "mlp"
    """Network over the inputs: 'mlp' (fixed-size flat input) or 'set' (permutation-invariant: per-entity
    embeddings of GPs, other UAVs and zones, mean+max pooled; one actor shared by all UAVs, no agent id,
    so a trained policy runs at any n_uavs, n_ground; docs/training.md)."""
    features: str | None = None
    """What the networks read: 'raw' (the flat observation and state) or 'rich' (the same as entities plus
    distances, nearest-UAV flags, link-budget powers and zone edge distances, derived in torch from the
    documented layout). Default: 'raw' for the mlp encoder, 'rich' for set (which needs it)."""
    share_policy: bool = False
    """One actor for all UAVs with a one-hot agent id (default: an independent actor per UAV, as the paper)."""
    critic_per_agent: bool = False
    """One centralised critic per UAV (the paper's literal layout); default: one per replica (same target V(s))."""

    # --- kickstart (train/learners/pretrain.py) ---
    pretrain: str = "none"
    """'heuristic': before the first iteration, behaviour-clone the built-in heuristic into the actors and fit
    the critic to its returns (one heuristic episode in each of pretrain_worlds fresh worlds per replica);
    'planner': the same with the planner (tirelay.planner, teacher_candidates x teacher_horizon) as the teacher;
    'none': start from the random initialisation."""
    pretrain_worlds: int = 512
    """Worlds per replica the teacher plays (one episode each) for pretrain."""
    pretrain_rounds: int = 1
    """Rounds of pretrain: 1 = behaviour cloning of the teacher's own episodes; each further round
    (DAgger) plays the cloned policy and adds its states, labelled with the teacher's actions."""
    pretrain_epochs: int = 10
    """Passes over the teacher's data in pretrain."""
    teacher_candidates: int = 16
    """pretrain = 'planner': the planner's candidate plans per world and step (K)."""
    teacher_horizon: int = 10
    """pretrain = 'planner': the planner's horizon in steps (H)."""
    pretrain_lr: float = 1e-3
    """Adam learning rate of pretrain (actors' means and critics)."""

    orbit: bool = False
    """Replace each move shorter than the hover threshold by the heuristic's small orbit step (part of the policy,
    as the shield; train/networks/shield.py): the hover penalty is not paid for meaning to stay."""
    shield: bool = False
    """Project each UAV's move out of the no-fly zones in its observation before the env sees it (part of the
    policy: training, evaluation and rendering; train/networks/shield.py)."""
    residual: float = 0.0
    """0: the actor's action is the action. R > 0: the actor learns a correction of the built-in heuristic's
    plan: its target position, power and altitude goal shifted by R x a x half their range, so training starts
    at the heuristic (residual policy learning; the base reads the true world state, like the heuristic;
    train/networks/actions.py)."""

    # --- Mix-Greedy exploration (Algorithm 1 lines 7-11, 16-17) ---
    eps: float | None = None
    """Initial ε: probability that a UAV's action is replaced by a uniform draw from the box
    (default 0.97 for mixgreedy, 0 for mappo)."""
    eps_decay: float = 0.5
    """ε <- max(eps_min, ε x eps_decay) every eps_decay_every world-steps."""
    eps_min: float = 0.05
    """Floor of ε."""
    eps_decays: int = 10
    """When eps_decay_every = 0: the number of decays spread evenly over the budget."""
    eps_decay_every: int = 0
    """World-steps per replica between decays; 0 = steps / eps_decays (resolved and saved)."""
    eps_correction: str = "mixture"
    """How the policy loss treats replaced actions: 'none' (as if from π, the paper), 'mixture'
    (behaviour density ε·U + (1-ε)·π in the ratio), 'drop' (critic only)."""

    # --- off-policy baselines: masac, maddpg (docs/baselines.md) ---
    buffer_size: int = 200_000
    """Replay capacity in world-steps per replica; the oldest are overwritten (masac, maddpg)."""
    batch_size: int = 1024
    """Transitions per replica in each gradient update (masac, maddpg)."""
    updates_per_step: float = 1.0
    """Gradient updates of every network per env step of all worlds (= worlds world-steps per replica);
    fractions carry over (masac, maddpg)."""
    warmup_steps: int = 10_000
    """World-steps per replica of uniform random actions before learning starts (masac, maddpg)."""
    tau: float = 0.005
    """Polyak rate of the target networks, θ' <- τ θ + (1 - τ) θ' after every update (masac, maddpg)."""
    pi_lr: float = 5e-4
    """Adam learning rate of the actors (masac, maddpg; MAPPO's is lr)."""
    q_lr: float = 1e-3
    """Adam learning rate of the Q critics (masac, maddpg; MAPPO's is critic_lr)."""
    alpha_lr: float = 3e-4
    """Adam learning rate of the entropy temperatures (masac)."""
    alpha_init: float = 0.1
    """Initial entropy temperature α of every UAV (masac)."""
    target_entropy: float = -3.0
    """Entropy each UAV's policy is steered to, in nats on the normalised action box (masac). SAC's usual
    -act_dim: -3, or -4 for the 4-D action of altitude_mode='action' (set it; it does not follow the env)."""
    noise_std: float = 0.5
    """Initial std of the Gaussian exploration noise on the normalised actions (maddpg)."""
    noise_std_end: float = 0.1
    """Final std of the exploration noise (maddpg)."""
    noise_decay: float = 0.5
    """Fraction of the budget over which the noise std falls linearly to noise_std_end (maddpg)."""

    # --- bookkeeping ---
    checkpoint_every: int = 20
    """Iterations between checkpoints (one is also written at the end)."""
    eval_every: int = 20
    """Iterations between deterministic evaluations on fixed fresh worlds (eval_return etc. in metrics.csv
    and learning_curve.png; one also after the last iteration); 0 turns them off."""
    eval_worlds: int = 64
    """Worlds (one episode each) per replica in each evaluation of eval_every."""
    tensorboard: bool = False
    """Also write TensorBoard events (needs the tensorboard package)."""
    threads: int = 1
    """Threads for training (0 = torch's default intra-op threads, one per core; -1 = auto: 2 when
    the machine is otherwise idle, else 1). MAPPO and Mix-Greedy MAPPO with 2+ split the update over
    that many lanes of one torch thread each, by default lane processes that also share the rollout's
    worlds (lanes_in) and each train their own actors and critics (lane_split: the same bits as one
    thread); MASAC and MADDPG use them as torch intra-op threads. 1 by default: with more, threads
    compete with the simulator's and other jobs (torch's intra-op threads were 5.6-8.7x slower on a
    shared 2-core machine, docs/training.md)."""
    lanes_in: str = "processes"
    """Where MAPPO's update lanes (threads >= 2) run: "processes" (each lane a process of one torch
    thread that also steps its share of the worlds in the rollout) or "threads" (threads of this
    process, the rollout on one of them). The same bits either way."""
    lane_split: str = "members"
    """What MAPPO's lane processes divide in the update: "members" (each lane trains its own
    actors and critics of the population on every row, clips and steps them itself: the same bits
    as one thread; where the members do not split evenly over the lanes, rows instead) or "rows"
    (every lane takes its part of each minibatch's rows for every member, main sums the parts, clips
    and steps; the arithmetic of runs saved before this field, and of thread lanes)."""

    def __post_init__(self) -> None:
        eps = self.eps if self.eps is not None else (PAPER_EPS if self.algo == "mixgreedy" else 0.0)
        object.__setattr__(self, "eps", float(eps))
        if self.features is None:
            object.__setattr__(self, "features", "rich" if self.encoder == "set" else "raw")
        if self.encoder == "set":  # the set actor is one network for every UAV
            object.__setattr__(self, "share_policy", True)
        if self.eps_decay_every == 0 and isinstance(self.steps, int) and isinstance(self.eps_decays, int) \
                and self.steps > 0 and self.eps_decays > 0:
            object.__setattr__(self, "eps_decay_every", max(1, self.steps // self.eps_decays))
        self.validate()

    # ------------------------------------------------------------- derived
    @property
    def seed_list(self) -> list[int]:
        return [self.seed + s for s in range(self.seeds)]

    @property
    def iteration_steps(self) -> int:
        """World-steps per replica in one iteration."""
        return self.rollout_steps * self.worlds

    @property
    def iterations(self) -> int:
        return math.ceil(self.steps / self.iteration_steps)

    def epsilon(self, world_steps: int) -> float:
        """ε after `world_steps` world-steps of a replica: max(eps_min, eps * eps_decay^k)."""
        if self.eps == 0.0:
            return 0.0
        k = world_steps // self.eps_decay_every
        return max(self.eps_min, self.eps * self.eps_decay ** k)

    # ---------------------------------------------------------- validation
    def validate(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            want = FIELD_KINDS[f.name]
            if want is int:
                need(isinstance(v, int) and not isinstance(v, bool), f"{f.name} must be an integer, got {v!r}")
            elif want is float:
                need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
                     f"{f.name} must be a finite number, got {v!r}")
            elif want is bool:
                need(isinstance(v, bool), f"{f.name} must be true or false, got {v!r}")
            elif want is str:
                need(isinstance(v, str), f"{f.name} must be a string, got {v!r}")
        need(self.algo in ALGOS, f"algo must be one of {ALGOS}, got {self.algo!r}")
        need(self.algo != "mappo" or self.eps == 0.0,
             f"algo 'mappo' is Mix-Greedy MAPPO with eps = 0, got eps={self.eps}; use --algo mixgreedy to explore")
        if self.algo in OFFPOLICY_ALGOS:
            need(self.eps == 0.0, f"eps (Mix-Greedy exploration) applies to mixgreedy only, got eps={self.eps} "
                 f"with algo {self.algo!r}; {self.algo} explores by its own policy noise")
            need(not self.share_policy, f"share_policy is not available for {self.algo}: one actor per UAV")
            need(not self.critic_per_agent, f"critic_per_agent is not available for {self.algo}: the team reward "
                 "makes per-UAV critics copies of one Q(s, a) (docs/baselines.md)")
            need(self.buffer_size >= self.worlds, f"buffer_size={self.buffer_size} must hold at least one env step "
                 f"of the {self.worlds} worlds")
        for name in ("buffer_size", "batch_size"):
            need(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        need(self.warmup_steps >= 0, f"warmup_steps must be >= 0, got {self.warmup_steps}")
        for name in ("updates_per_step", "pi_lr", "q_lr", "alpha_lr", "alpha_init"):
            need(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)}")
        need(0.0 < self.tau <= 1.0, f"tau must be in (0, 1], got {self.tau}")
        for name in ("noise_std", "noise_std_end"):
            need(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        need(0.0 <= self.noise_decay <= 1.0, f"noise_decay must be in [0, 1], got {self.noise_decay}")
        need(self.eps_correction in EPS_CORRECTIONS,
             f"eps_correction must be one of {EPS_CORRECTIONS}, got {self.eps_correction!r}")
        need(self.features in FEATURES, f"features must be one of {FEATURES}, got {self.features!r}")
        need(self.pretrain in PRETRAINS, f"pretrain must be one of {PRETRAINS}, got {self.pretrain!r}")
        need(self.pretrain == "none" or self.algo not in OFFPOLICY_ALGOS,
             f"pretrain applies to mixgreedy and mappo, got algo {self.algo!r}")
        need(self.pretrain_lr > 0, f"pretrain_lr must be > 0, got {self.pretrain_lr}")
        need(self.encoder in ENCODERS, f"encoder must be one of {ENCODERS}, got {self.encoder!r}")
        need(self.encoder != "set" or self.features == "rich",
             f"the set encoder reads entity features: features must be 'rich', got {self.features!r}")
        if self.algo in OFFPOLICY_ALGOS:
            need(self.encoder == "mlp" and self.features == "raw" and not self.shield and not self.orbit,
                 f"{self.algo} uses the mlp encoder on raw inputs; encoder/features/shield/orbit apply to mixgreedy "
                 "and mappo")
        need(0.0 <= self.residual <= 2.0, f"residual must be in [0, 2] (a fraction of the action range), "
             f"got {self.residual}")
        need(self.residual == 0.0 or (self.algo not in OFFPOLICY_ALGOS and self.pretrain == "none"),
             f"residual applies to mixgreedy and mappo without pretrain (its start is the heuristic already), "
             f"got algo {self.algo!r}, pretrain {self.pretrain!r}")
        need(self.activation in ACTIVATIONS, f"activation must be one of {ACTIVATIONS}, got {self.activation!r}")
        need(self.tanh in TANHS, f"tanh must be one of {TANHS}, got {self.tanh!r}")
        for name in ("steps", "worlds", "seeds", "rollout_steps", "epochs", "minibatches", "hidden", "layers",
                     "pretrain_worlds", "pretrain_epochs", "pretrain_rounds", "teacher_horizon",
                     "checkpoint_every", "eps_decays", "eps_decay_every"):
            need(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        need(self.teacher_candidates >= 2, f"teacher_candidates must be >= 2, got {self.teacher_candidates}")
        need(self.seed >= 0, f"seed must be >= 0, got {self.seed}")
        need(self.eval_every >= 0, f"eval_every must be >= 0 (0 = off), got {self.eval_every}")
        need(self.eval_worlds >= 1, f"eval_worlds must be >= 1, got {self.eval_worlds}")
        need(self.lanes_in in LANES_IN, f"lanes_in must be one of {LANES_IN}, got {self.lanes_in!r}")
        need(self.lane_split in LANE_SPLITS, f"lane_split must be one of {LANE_SPLITS}, got {self.lane_split!r}")
        need(self.threads >= -1, f"threads must be >= -1 (0 = torch's default, -1 = auto), got {self.threads}")
        need(self.rollout_steps * self.worlds >= self.minibatches,
             f"minibatches={self.minibatches} exceeds the {self.rollout_steps * self.worlds} world-steps "
             "of an iteration")
        for name in ("lr", "critic_lr", "adam_eps", "max_grad_norm"):
            need(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("clip", "value_clip", "ent_coef", "shaping", "shaping_nfz"):
            need(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("gamma", "gae_lambda", "eps", "eps_decay", "eps_min"):
            need(0.0 <= getattr(self, name) <= 1.0, f"{name} must be in [0, 1], got {getattr(self, name)}")
        need(0.0 < self.value_norm_beta < 1.0, f"value_norm_beta must be in (0, 1), got {self.value_norm_beta}")
        need(self.eps_min <= self.eps or self.eps == 0.0,
             f"eps_min={self.eps_min} is above the initial eps={self.eps}")
        need(self.eps < 1.0 or self.eps_correction != "mixture",
             "eps=1 leaves no policy samples; use eps < 1")

    # --------------------------------------------------------- conversions
    @property
    def net_activation(self) -> str:
        """The networks' activation: 'relu', 'tanh' (computed as 2σ(2x) - 1) or 'tanh_torch'."""
        return "tanh_torch" if self.activation == "tanh" and self.tanh == "torch" else self.activation

    def replace(self, **changes: Any) -> "TrainConfig":
        unknown = sorted(set(changes) - set(FIELD_KINDS))
        if unknown:
            raise unknown_fields_error("TrainConfig", unknown, FIELD_KINDS)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        unknown = sorted(set(data) - set(FIELD_KINDS))
        if unknown:
            raise unknown_fields_error("TrainConfig", unknown, FIELD_KINDS)
        data = {k: float(v) if FIELD_KINDS[k] is float and isinstance(v, int) and not isinstance(v, bool) else v
                for k, v in data.items()}
        return cls(**data)

    @classmethod
    def from_saved(cls, data: dict[str, Any]) -> "TrainConfig":
        """A config that a run saved whole (checkpoint, config.toml, sweep plan): a field it lacks was
        added after it was written and takes the value that reproduces that run (`SAVED_BEFORE`)."""
        return cls.from_dict({**{k: v for k, v in SAVED_BEFORE.items() if k not in data}, **data})


# fields whose default changed the arithmetic when they were added: a saved config without them was
# trained the old way (configs saved whole always hold every field of their time)
SAVED_BEFORE: dict[str, Any] = {"tanh": "torch", "lane_split": "rows"}

FIELD_KINDS = {f.name: {"int": int, "float": float, "bool": bool, "str": str, "float | None": float,
                                "str | None": str}[f.type]
               for f in fields(TrainConfig)}


# ------------------------------------------------------------------ TOML
def run_config_toml(env: RelayConfig, train: TrainConfig) -> str:
    """The resolved run config: `[env]` (RelayConfig) and `[train]` (TrainConfig)."""
    import tomli_w

    train_d = {k: v for k, v in train.to_dict().items() if v is not None}
    return "# tirelay training run: env = RelayConfig, train = TrainConfig\n" + tomli_w.dumps(
        {"env": env.to_dict(), "train": train_d})


def read_run_config(path: str | Path) -> tuple[RelayConfig, dict[str, Any]]:
    """A TOML file's env config (top level or `[env]`) and its `[train]` table (a dict)."""
    p = Path(path)
    data = read_toml(p)
    train = data.pop("train", {})
    if not isinstance(train, dict):
        raise ValueError(f"config {p}: [train] must be a table, got {train!r}")
    env = data["env"] if isinstance(data.get("env"), dict) else data
    return RelayConfig.from_dict(env), train
