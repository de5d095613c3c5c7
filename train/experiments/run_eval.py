"""Evaluate a finished run folder: every replica's final policy on fresh worlds, at the run's
own env and at other env settings (e.g. n_nfz = 1..19), as plain JSON-able numbers.

Each replica is evaluated on the same fresh worlds (`seed`, unused in training), so replicas
differ only by their policy. A replica's number for a metric is its mean over `episodes`
first episodes (`tirelay.train.evaluate.evaluate`); the statistics unit downstream is the
replica (seed), not the episode.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tirelay.config import RelayConfig
from tirelay.policies import make_policy
from tirelay.train.checkpoint import TrainedPolicy, configs_of, load_checkpoint, replica_actor
from tirelay.train.evaluate import EVAL_SEED, across_replicas, evaluate


def evaluate_run(run_dir: str | Path, episodes: int, deterministic: bool = True, seed: int = EVAL_SEED,
                 at: dict[str, list] | None = None, builtin: list[str] = ()) -> dict[str, Any]:
    """{"settings": [{"overrides": {}, "per_replica": [summary...], "across": {...}}, ...], ...}.

    The first setting is the run's own env; then one per value of each `at` field. Each
    `builtin` policy (tirelay.policies) is evaluated on the same worlds of every setting, as
    a reference line: {"builtin": {name: summary}} (one policy, so no spread over seeds)."""
    payload = load_checkpoint(run_dir)
    train_env, tc = configs_of(payload)
    if seed in tc.seed_list:
        raise ValueError(f"evaluation seed {seed} is one of the training seeds {tc.seed_list}: "
                         "evaluate on fresh worlds")
    actors = [replica_actor(payload, r) for r in range(tc.seeds)]
    overrides: list[dict[str, Any]] = [{}]
    for key, values in (at or {}).items():
        overrides += [{key: v} for v in values]
    t0 = time.perf_counter()
    settings = []
    for ov in overrides:
        cfg = RelayConfig.from_dict({**train_env.to_dict(), **ov})
        per_replica = []
        for actor in actors:
            stats = evaluate(cfg, lambda s, a=actor: TrainedPolicy(a, train_env, deterministic, seed=s), episodes,
                             seed)
            per_replica.append(stats.summary())
        setting = {"overrides": ov, "per_replica": per_replica, "across": across_replicas(dict(enumerate(per_replica)))}
        if builtin:
            setting["builtin"] = {name: evaluate(cfg, lambda s, n=name: make_policy(n, cfg, seed=s), episodes,
                                                 seed).summary() for name in builtin}
        settings.append(setting)
    return {"episodes": episodes, "seed": seed, "deterministic": deterministic, "seeds": tc.seed_list,
            "env_steps": int(payload["learner"]["env_steps"]), "iterations": int(payload["learner"]["iteration"]),
            "train_wall_s": float(payload.get("extra", {}).get("wall_s", 0.0)),
            "eval_wall_s": time.perf_counter() - t0, "settings": settings}
