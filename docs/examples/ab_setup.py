"""What the in-process A/B scripts (torchscript_ab.py, optim_ab.py) share: their command line
`ALGO THREADS [field=value ...]` turned into a TrainConfig and the number of update lanes."""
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
