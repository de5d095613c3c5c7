"""What the in-process A/B scripts (torchscript_ab.py, optim_ab.py) share: their command line
`ALGO THREADS [field=value ...]` turned into a TrainConfig and the number of update lanes; and what
the part timers (part_rows.py, mlp_backward.py) share: a MAPPO training batch after a real rollout."""
import torch

from tirelay import RelayConfig
from tirelay.train.config import OFFPOLICY_ALGOS, TrainConfig
from tirelay.train.runner import thread_plan


def ab_config(argv: list[str]) -> tuple[str, int, TrainConfig, int, bool]:
    """(algo, threads, config, lanes, off-policy) for one replica; an off-policy learner learns from
    its first iteration on (a warm-up of one env step)."""
    algo, threads = argv[0], int(argv[1])
    fields = {key: int(value) for key, value in (arg.split("=") for arg in argv[2:])}
    offpolicy = algo in OFFPOLICY_ALGOS
    if offpolicy:
        fields.setdefault("warmup_steps", 256)
    tc = TrainConfig.from_dict({"algo": algo, "seeds": 1, "threads": threads, **fields})
    _, lanes = thread_plan(tc)  # process-wide thread settings, as a training run makes them
    return algo, threads, tc, lanes, offpolicy


def batch_after_rollout(tc: TrainConfig):
    """(learner, training batch, actor shuffle (P_a, B_a), critic shuffle (S, B_c)) of a one-lane MAPPO
    after one iteration and one more rollout."""
    from tirelay.train.learners.mappo import MAPPO

    learner = MAPPO(RelayConfig(), tc)
    learner.iterate()
    learner.collect()
    with torch.no_grad():
        batch = learner._training_batch()
    perm_c, perm_a = learner._permutations(batch.obs.shape[1], batch.state.shape[1])
    return learner, batch, perm_a, perm_c
