"""A training run in a folder: config.toml, metrics.csv, checkpoint.pt, learning_curve.png.

`train()` refuses a non-empty folder unless resuming; resuming loads the last checkpoint
(written only at iteration boundaries) and continues exactly where it left off.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from tirelay.config import RelayConfig
from tirelay.io import atomic_write_text
from tirelay.train.algos import make_learner
from tirelay.train.checkpoint import CHECKPOINT_NAME, configs_of, load_checkpoint, save_checkpoint
from tirelay.train.config import TrainConfig, run_config_toml
from tirelay.train.eval_curve import EvalCurve
from tirelay.train.learner import Learner
from tirelay.train.logger import MetricsLog, plot_learning_curve

# TrainConfig fields that a resumed run may change (the rest define the run).
RESUMABLE_CHANGES = ("steps", "checkpoint_every", "tensorboard", "threads", "eval_every", "eval_worlds")


def set_threads(threads: int) -> None:
    """torch's intra-op thread count for this process (0 leaves torch's default)."""
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


def prepare_resume(run_dir: Path, changes: dict, env_changes: bool) -> tuple[RelayConfig, TrainConfig, dict]:
    """Configs of the run to resume, with the allowed `changes` applied; clear errors otherwise."""
    ckpt = Path(run_dir) / CHECKPOINT_NAME
    if not ckpt.exists():
        raise FileNotFoundError(f"nothing to resume in {run_dir}: no {CHECKPOINT_NAME} "
                                "(start a new run without --resume)")
    payload = load_checkpoint(ckpt)
    env_cfg, tc = configs_of(payload)
    if env_changes:
        raise ValueError("--config/--set cannot change a resumed run's env; it continues with the env in "
                         f"{run_dir / 'config.toml'}")
    bad = {k: v for k, v in changes.items() if k not in RESUMABLE_CHANGES and getattr(tc, k) != v}
    if bad:
        k = sorted(bad)[0]
        raise ValueError(f"--resume continues the saved run: {k} is {getattr(tc, k)!r} there, got {bad[k]!r}; "
                         f"only {', '.join(RESUMABLE_CHANGES)} may change on resume")
    tc = tc.replace(**{k: v for k, v in changes.items() if k in RESUMABLE_CHANGES})
    return env_cfg, tc, payload


def train(run_dir: str | Path, env_cfg: RelayConfig | None = None, tc: TrainConfig | None = None,
          resume: bool = False, resume_changes: dict | None = None, env_changes: bool = False,
          progress: bool = True, stop_after: int | None = None) -> Learner:
    """Train in `run_dir`. `stop_after` (tests): return after that many iterations of this call,
    as if the process had been killed there (no final checkpoint or plot)."""
    run_dir = Path(run_dir)
    if resume:
        env_cfg, tc, payload = prepare_resume(run_dir, resume_changes or {}, env_changes)
    else:
        if run_dir.exists() and any(run_dir.iterdir()):
            held = ", ".join(sorted(p.name for p in run_dir.iterdir())[:5])
            raise ValueError(f"run folder {run_dir} is not empty (holds {held}); pass --resume to continue "
                             "that run, or choose another --out")
        run_dir.mkdir(parents=True, exist_ok=True)
        payload = None
    atomic_write_text(run_dir / "config.toml", run_config_toml(env_cfg, tc))

    set_threads(tc.threads)
    learner = make_learner(env_cfg, tc)  # MAPPO's Learner, MADDPG or MASAC
    wall = 0.0
    if payload is not None:
        learner.load_state_dict(payload["learner"])
        wall = float(payload["extra"].get("wall_s", 0.0))
    if payload is None and tc.pretrain == "heuristic":
        from tirelay.train.pretrain import pretrain_from_heuristic

        t0 = time.perf_counter()
        fit = pretrain_from_heuristic(learner)
        wall += time.perf_counter() - t0
        if progress:
            print(f"pretrained on the heuristic (return {fit['heuristic_return']:.1f}): action MSE "
                  f"{fit['bc_mse']:.4f}, value MSE {fit['value_mse']:.4f}", file=sys.stderr)
    log = MetricsLog(run_dir, resume_iteration=learner.iteration if resume else None, tensorboard=tc.tensorboard)
    seeds = tc.seed_list
    from tqdm import tqdm

    bar = tqdm(total=tc.steps, initial=min(learner.env_steps, tc.steps), unit="step", unit_scale=True,
               dynamic_ncols=True, disable=not progress, desc=f"{tc.algo} x{tc.seeds}",
               mininterval=0.5 if sys.stderr.isatty() else 30.0)  # a log file gets a line per 30 s
    curve = EvalCurve(tc.eval_worlds)
    done_here = 0
    saved_at = None  # iteration of the last checkpoint written by this call
    last_return = math.nan
    try:
        while learner.env_steps < tc.steps:
            t0 = time.perf_counter()
            m = learner.iterate()
            dt = time.perf_counter() - t0
            wall += dt
            sps = tc.seeds * tc.iteration_steps / dt
            if tc.eval_every and (learner.iteration % tc.eval_every == 0 or learner.env_steps >= tc.steps):
                t1 = time.perf_counter()
                m.update(curve(learner))
                wall += time.perf_counter() - t1
            metrics = {k: [float(x) for x in v.tolist()] for k, v in m.items()}
            log.write(learner.iteration, seeds, learner.env_steps, wall, sps, metrics)
            finished = [r for r in metrics["return_mean"] if not math.isnan(r)]
            if finished:
                last_return = sum(finished) / len(finished)
            bar.update(min(learner.env_steps, tc.steps) - bar.n)
            bar.set_postfix(sps=f"{sps:,.0f}", ret=f"{last_return:.1f}", eps=f"{metrics['eps'][0]:.3f}")
            if learner.iteration % tc.checkpoint_every == 0:
                save_checkpoint(run_dir / CHECKPOINT_NAME, learner, {"wall_s": wall})
                saved_at = learner.iteration
            done_here += 1
            if stop_after is not None and done_here >= stop_after:
                return learner
    finally:
        bar.close()
        log.close()
    if saved_at != learner.iteration:  # the final one, unless the last iteration just wrote it
        save_checkpoint(run_dir / CHECKPOINT_NAME, learner, {"wall_s": wall})
    plot_learning_curve(run_dir, title=f"{tc.algo} ({tc.seeds} seed{'s' if tc.seeds > 1 else ''})")
    return learner
