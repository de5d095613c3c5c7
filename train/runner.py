"""A training run in a folder: config.toml, metrics.csv, checkpoint.pt, learning_curve.png.

`train()` refuses a non-empty folder unless resuming; resuming loads the last checkpoint
(written only at iteration boundaries: before the first update, then every checkpoint_every
iterations and at the end) and continues exactly where it left off. A folder stopped before
its first checkpoint holds only config.toml (and metrics.csv): resuming it starts that run
again from the beginning with the saved config. Nothing is ever deleted.

One process trains in a folder at a time: `train()` holds it (tirelay.locks; a second one
refuses with the holder's PID). A write that fails (a full disk: tirelay.io.WriteFailed) and
a learner whose losses, gradients, parameters or actions stop being finite
(tirelay.train.divergence.Diverged) stop the run with one line that names the last
checkpoint, intact and finite, and the command that continues from it.

Ctrl-C or SIGTERM (tirelay.interrupts) are requests polled at safe points: before the first
iteration (building, compiling, pretraining) the work is abandoned at the next one; from
then on the current iteration finishes, the checkpoint, metrics row and learning curve are
written, and `Interrupted` says how to continue.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from pathlib import Path

from tirelay import interrupts, locks
from tirelay.config import RelayConfig
from tirelay.env import NonFiniteActions
from tirelay.io import WriteFailed, atomic_write_json, atomic_write_text
from tirelay.train.algos import make_learner
from tirelay.train.allocator import keep_freed_memory
from tirelay.train.checkpoint import CHECKPOINT_NAME, configs_of, load_checkpoint, save_checkpoint
from tirelay.train.config import OFFPOLICY_ALGOS, TrainConfig, read_run_config, run_config_toml
from tirelay.train.divergence import Diverged, actions_diverged, advice, check_finite, lower_rates_flags
from tirelay.train.eval_curve import EvalCurve
from tirelay.train.learners.population import PopulationLearner
from tirelay.train.logger import MetricsLog, last_logged_return, plot_learning_curve

# TrainConfig fields that a resumed run may change (the rest define the run): the budget, the
# bookkeeping, how the work is spread, and the step sizes (a diverged run goes on with lower ones).
RESUMABLE_CHANGES = ("steps", "checkpoint_every", "tensorboard", "threads", "lanes_in", "lane_split", "eval_every",
                     "eval_worlds", "lr", "critic_lr", "pi_lr", "q_lr", "alpha_lr", "max_grad_norm")


# `threads = -1` (auto) takes 2 torch threads only when the 1-minute load average, this
# process's start-up included, is under this: a second thread is 1.4x faster on an idle
# 2-core machine and several times slower on a shared one.
AUTO_THREADS_MAX_LOAD = 0.5


def resolve_threads(threads: int) -> int:
    """The thread count `threads` means here: -1 (auto) -> 2 on an idle machine with 2+ cores, else 1."""
    if threads != -1:
        return threads
    cores = os.cpu_count() or 1
    return 2 if cores >= 2 and os.getloadavg()[0] < AUTO_THREADS_MAX_LOAD else 1


def set_threads(threads: int, lanes: bool = False) -> int:
    """Set this process's torch threads for `threads` (0 leaves torch's default, -1 is auto) and
    return the count used. With `lanes` (a learner that splits its update over threads: MAPPO) and
    2+ threads, torch gets one intra-op thread and the count returned is the lanes' (see
    docs/engineering.md: two lanes measured faster than two intra-op threads); otherwise torch's
    intra-op threads are set to the count."""
    import torch

    n = resolve_threads(threads)
    if lanes and n >= 2:
        torch.set_num_threads(1)
        return n
    if n > 0:
        torch.set_num_threads(n)
    return torch.get_num_threads()


def thread_plan(tc: TrainConfig) -> tuple[int, int]:
    """Set this process up for training with `tc`: its torch threads (set_threads), and freed
    memory kept for the next tensor (tirelay.train.allocator). Returns (threads used, MAPPO's
    update lanes: the threads where the learner splits its update over them, else 1)."""
    keep_freed_memory()
    splits = tc.algo not in OFFPOLICY_ALGOS
    used = set_threads(tc.threads, splits)
    return used, used if splits and used >= 2 else 1


def prepare_resume(run_dir: Path, changes: dict, env_changes: bool) -> tuple[RelayConfig, TrainConfig, dict | None]:
    """Configs of the run to resume, with the allowed `changes` applied, and its checkpoint's
    payload (None: the run stopped before its first checkpoint and starts again from its
    saved config.toml); clear errors otherwise."""
    ckpt, saved = Path(run_dir) / CHECKPOINT_NAME, Path(run_dir) / "config.toml"
    if ckpt.exists():
        payload = load_checkpoint(ckpt)
        env_cfg, tc = configs_of(payload)
    elif saved.exists():
        payload = None
        env_cfg, table = read_run_config(saved)
        tc = TrainConfig.from_saved(table)
    else:
        raise FileNotFoundError(f"nothing to resume in {run_dir}: no {CHECKPOINT_NAME} and no config.toml "
                                "(start a new run without --resume)")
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
          progress: bool = True, stop_after: int | None = None) -> PopulationLearner:
    """Train in `run_dir`. `stop_after` (tests): return after that many iterations of this call,
    as if the process had been killed there (no final checkpoint or plot). Raises
    `tirelay.interrupts.Interrupted` on Ctrl-C / SIGTERM, after keeping what can be kept;
    `tirelay.locks.FolderHeld` if another process trains in `run_dir`; `WriteFailed` and
    `Diverged` with what was kept and how to go on."""
    run_dir = Path(run_dir)
    kept: dict = {}  # "checkpoint": iteration of the last checkpoint on disk; "tc": the run's config
    with interrupts.handling(), interrupts.deferred(), _holding(run_dir, resume):
        try:
            return _train(run_dir, env_cfg, tc, resume, resume_changes, env_changes, progress, stop_after, kept)
        except interrupts.Interrupted as e:
            if not e.message:  # stopped before this call's first iteration finished
                if (run_dir / CHECKPOINT_NAME).exists():
                    e.where = "before its first iteration"
                    e.message = (f"interrupted before the first iteration; {run_dir} keeps its last checkpoint; "
                                 f"continue with: tirelay train --out {run_dir} --resume")
                elif (run_dir / "config.toml").exists():
                    e.where = "before its first checkpoint"
                    e.message = (f"interrupted before the first checkpoint of {run_dir}; start it again with: "
                                 f"tirelay train --out {run_dir} --resume")
                else:
                    e.message = "interrupted before the run folder was written; run the same command again"
            raise
        except WriteFailed as e:
            e.kept, command = _what_is_kept(run_dir, kept)
            e.then = f"{e.once}, {command}"
            raise
        except Diverged as e:
            tc = kept["tc"]
            e.kept, command = _what_is_kept(run_dir, kept)
            e.change, e.then = advice(tc), f"{command} {lower_rates_flags(tc)}"
            raise


def _holding(run_dir: Path, resume: bool):
    """The run folder's lock (tirelay.locks); none for a resume of a folder that is not there
    (prepare_resume says so), which would otherwise be created."""
    if resume and not run_dir.is_dir():
        return contextlib.nullcontext()
    return locks.hold(run_dir, "tirelay train")


def _what_is_kept(run_dir: Path, kept: dict) -> tuple[str, str]:
    """(what is intact, what the command that goes on does: 'continue with: tirelay train ...')
    after a stop that is no signal."""
    if "checkpoint" in kept:
        return (f"the last checkpoint, at iteration {kept['checkpoint']}, is intact in {run_dir / CHECKPOINT_NAME}",
                f"continue with: tirelay train --out {run_dir} --resume")
    if (run_dir / "config.toml").exists():
        return "no checkpoint was written yet", f"start the run again with: tirelay train --out {run_dir} --resume"
    return "", "run the same command again"


def _train(run_dir: Path, env_cfg, tc, resume, resume_changes, env_changes, progress, stop_after,
           kept: dict) -> PopulationLearner:
    payload = None
    if resume:
        env_cfg, tc, payload = prepare_resume(run_dir, resume_changes or {}, env_changes)
        if payload is not None:
            kept["checkpoint"] = int(payload["learner"]["iteration"])
        elif progress:
            print(f"{run_dir} stopped before its first checkpoint: starting that run again from the beginning "
                  "with its config.toml", file=sys.stderr)
    else:
        others = sorted(p.name for p in run_dir.iterdir() if p.name != locks.LOCK_NAME) if run_dir.exists() else []
        if others:
            held = ", ".join(others[:5])
            raise ValueError(f"run folder {run_dir} is not empty (holds {held}); pass --resume to continue "
                             "that run, or choose another --out")
        run_dir.mkdir(parents=True, exist_ok=True)
    kept["tc"] = tc
    atomic_write_text(run_dir / "config.toml", run_config_toml(env_cfg, tc))
    interrupts.raise_if_requested()

    used, lanes = thread_plan(tc)
    if tc.threads == -1 and progress:
        how = "update lanes" if lanes > 1 else "torch thread(s)"
        print(f"threads auto: {used} {how} (1-minute load {os.getloadavg()[0]:.2f})", file=sys.stderr)
    learner = make_learner(env_cfg, tc, lanes=lanes)  # MAPPO (mappo, mixgreedy), MADDPG or MASAC
    interrupts.raise_if_requested()
    wall = 0.0
    if payload is not None:
        learner.load_state_dict(payload["learner"])
        wall = float(payload["extra"].get("wall_s", 0.0))
    if payload is None and tc.pretrain != "none":
        from tirelay.train.learners.pretrain import pretrain

        t0 = time.perf_counter()
        fit = pretrain(learner)
        wall += time.perf_counter() - t0
        fit["wall_s"] = time.perf_counter() - t0
        atomic_write_json(run_dir / "pretrain.json", fit)
        if progress:
            print(f"pretrained on the {tc.pretrain} (return {fit['teacher_return']:.1f}; "
                  f"{fit['teacher_simulated_steps']:,} world-steps simulated by it): action MSE "
                  f"{fit['bc_mse']:.4f}, value MSE {fit['value_mse']:.4f}", file=sys.stderr)
    interrupts.raise_if_requested()
    resumed = payload is not None
    log = MetricsLog(run_dir, resume_iteration=learner.iteration if resumed else None, tensorboard=tc.tensorboard,
                     resume_env_steps=learner.env_steps if resumed else None,
                     config_text=(run_dir / "config.toml").read_text())
    seeds = tc.seed_list
    from tqdm import tqdm

    bar = tqdm(total=tc.steps, initial=min(learner.env_steps, tc.steps), unit="step", unit_scale=True,
               dynamic_ncols=True, disable=not progress, desc=f"{tc.algo} x{tc.seeds}",
               mininterval=0.5 if sys.stderr.isatty() else 30.0)  # a log file gets a line per 30 s
    curve = EvalCurve(tc.eval_worlds)
    done_here = 0
    saved_at = None  # iteration of the last checkpoint written by this call
    last_return = last_logged_return(run_dir / "metrics.csv") if resumed else math.nan  # the bar's ret=

    def checkpoint() -> None:
        nonlocal saved_at
        save_checkpoint(run_dir / CHECKPOINT_NAME, learner, {"wall_s": wall})
        saved_at = kept["checkpoint"] = learner.iteration

    try:  # signals are deferred (train()): the loop stops at the next iteration boundary
        if not resumed:  # a finite state to go back to should the first updates diverge
            interrupts.raise_if_requested()
            checkpoint()
        while learner.env_steps < tc.steps and not interrupts.requested():
            t0 = time.perf_counter()
            try:
                m = learner.iterate()
            except NonFiniteActions as e:  # the policy overflowed after the last check
                raise actions_diverged(learner, e) from None
            dt = time.perf_counter() - t0
            wall += dt
            sps = tc.seeds * tc.iteration_steps / dt
            if tc.eval_every and (learner.iteration % tc.eval_every == 0 or learner.env_steps >= tc.steps):
                t1 = time.perf_counter()
                m.update(curve(learner))
                wall += time.perf_counter() - t1
            metrics = {k: [float(x) for x in v.tolist()] for k, v in m.items()}
            log.write(learner.iteration, seeds, learner.env_steps, wall, sps, metrics)
            check_finite(learner, metrics)  # before the checkpoint: every checkpoint is finite
            finished = [r for r in metrics["return_mean"] if not math.isnan(r)]
            if finished:
                last_return = sum(finished) / len(finished)
            bar.update(min(learner.env_steps, tc.steps) - bar.n)
            bar.set_postfix(sps=f"{sps:,.0f}", ret="-" if math.isnan(last_return) else f"{last_return:.1f}", eps=f"{metrics['eps'][0]:.3f}")
            if learner.iteration % tc.checkpoint_every == 0:
                checkpoint()
            done_here += 1
            if stop_after is not None and done_here >= stop_after:
                return learner
        if saved_at != learner.iteration:  # the final one, unless the last iteration just wrote it
            checkpoint()
        png = plot_learning_curve(run_dir, title=f"{tc.algo} ({tc.seeds} seed{'s' if tc.seeds > 1 else ''})")
        log.image("learning_curve", png, learner.env_steps)
    except BaseException:
        learner.close()  # lane processes, if any
        raise
    finally:
        bar.close()
        log.close()
    signum = interrupts.requested()
    if signum is not None:
        learner.close()
        where = (f"at iteration {learner.iteration} ({learner.env_steps:,} world-steps)"
                 if learner.env_steps < tc.steps else "after the last iteration (the run is complete)")
        raise interrupts.Interrupted(signum, f"interrupted {where}; checkpoint, metrics.csv and learning curve "
                                             f"written; continue with: tirelay train --out {run_dir} --resume",
                                     where=where)
    return learner
