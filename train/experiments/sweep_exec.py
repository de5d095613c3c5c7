"""Running a sweep: one worker process per run, resumable, safe to kill -9.

Sweep folder layout:
    sweep.json          the plan (runs, resolved configs, evaluation, paper values)
    plans/RUN.toml      the run's config: `tirelay train --config plans/RUN.toml --out RUN`
    logs/RUN.log        the worker's output
    RUN/                a normal trainer run folder (config.toml, metrics.csv, checkpoint.pt, ...)
    RUN/run.lock        held while a worker (or anything else) writes the run (tirelay.locks)
    RUN/result.json     written atomically last: the run is finished exactly when it exists

A worker (`tirelay sweep-run SWEEP_DIR RUN`) calls the trainer (`runner.train`, resuming
by the trainer's rule when the run folder exists), evaluates the final policy and writes result.json. Workers are
subprocesses (locally, or inside Ray tasks) in their own process group, that die with their
parent (PR_SET_PDEATHSIG), and each holds its run folder (tirelay.locks, the trainer's lock),
so a killed sweep leaves no orphan writing into a run and no run is ever trained twice at
once. Two sweeps on one folder split its runs: a sweep skips a run that another process holds
(its worker exits HELD_EXIT when it finds the run taken after all), goes on with the others,
and at its end waits for the skipped ones: finished there, or taken up here where their holder
stopped without finishing. Ctrl-C or SIGTERM to the sweep is passed to each running worker
once (a terminal's Ctrl-C reaches only the sweep); the workers stop at an iteration boundary
with a checkpoint and the sweep waits.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from tirelay import locks
from tirelay.io import WriteFailed, atomic_write_json, atomic_write_text, reporting_failure
from tirelay.train.config import OFFPOLICY_ALGOS
from tirelay.train.experiments.sweep import RunPlan, SweepError, SweepPlan

PLAN_NAME = "sweep.json"
RESULT_NAME = "result.json"
RESULT_FORMAT = "tirelay-sweep-result"
# Cost model for the estimates of `tirelay sweep` (docs/sweeps.md, "Costs"), measured on the
# 2-core development machine while other engineers' training jobs shared it: world-steps/s
# of one training worker over all its replicas with 3 UAVs, for the on-policy learners
# (mixgreedy, mappo: 37k measured with one other job running, 17k-22k with several; 5 UAVs
# and 7 GPs: 11k-13.5k) and the off-policy ones (masac, maddpg: 5k-7.8k), scaled by
# (1 + n_uavs) / 4; evaluation world-steps/s; the start-up of one worker.
TRAIN_WORLD_STEPS_PER_S = 25000.0
OFFPOLICY_WORLD_STEPS_PER_S = 6000.0
EVAL_WORLD_STEPS_PER_S = 100000.0
WORKER_START_S = 10.0
# A worker's exit code when another process holds its run (sysexits' EX_TEMPFAIL: try again later).
HELD_EXIT = 75


# ------------------------------------------------------------------ folder and state
def load_plan(sweep_dir: str | Path) -> SweepPlan:
    p = Path(sweep_dir) / PLAN_NAME
    if not p.exists():
        raise FileNotFoundError(f"{sweep_dir} is not a sweep folder: no {PLAN_NAME} (run `tirelay sweep` first)")
    return SweepPlan.from_dict(json.loads(p.read_text()))


def read_result(run_dir: Path) -> dict | None:
    """The run's result.json, or None when the run is not finished."""
    p = Path(run_dir) / RESULT_NAME
    if not p.exists():
        return None
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError:
        return None  # cannot happen with atomic writes; treated as unfinished
    return d if d.get("format") == RESULT_FORMAT else None


def run_state(sweep_dir: Path, run: RunPlan) -> str:
    """'finished', 'resume' (a checkpoint exists), or 'new'."""
    d = Path(sweep_dir) / run.name
    if read_result(d) is not None:
        return "finished"
    if (d / "checkpoint.pt").exists():
        return "resume"
    return "new"


def check_run_folder(sweep_dir: Path, run: RunPlan) -> None:
    """A run folder left by an earlier sweep must hold the run this plan describes."""
    cfg = Path(sweep_dir) / run.name / "config.toml"
    if not cfg.exists():
        return
    from tirelay.train.config import TrainConfig, read_run_config

    env, table = read_run_config(cfg)
    saved = {"env": env.to_dict(), "train": TrainConfig.from_saved(table).to_dict()}
    for part in ("env", "train"):
        for key, want in getattr(run, part).items():
            have = saved[part].get(key)
            if have != want:
                hint = " (another budget?)" if key in ("steps", "seeds", "worlds") else ""
                raise SweepError(f"run folder {cfg.parent} holds a different run: {part} field {key} is {have!r} "
                                 f"there, this sweep plans {want!r}{hint}; choose another --out, or delete "
                                 "that folder")


def prepare_sweep_dir(sweep_dir: Path, plan: SweepPlan) -> list[str]:
    """Write sweep.json and plans/*.toml (the caller has checked existing run folders with
    `check_run_folder`). Returns notes to print."""
    from tirelay.train.config import run_config_toml

    sweep_dir = Path(sweep_dir)
    notes = []
    old = sweep_dir / PLAN_NAME
    if old.exists():
        try:
            previous = {r["name"] for r in json.loads(old.read_text())["runs"]}
        except (json.JSONDecodeError, KeyError):
            previous = set()
        gone = sorted(previous - {r.name for r in plan.runs})
        if gone:
            notes.append(f"runs of the previous plan no longer planned (left in place, not reported): {gone}")
    atomic_write_json(sweep_dir / PLAN_NAME, plan.to_dict())
    for run in plan.runs:
        env, tc = run.configs()
        atomic_write_text(sweep_dir / "plans" / f"{run.name}.toml", run_config_toml(env, tc))
    (sweep_dir / "logs").mkdir(exist_ok=True)
    return notes


# ------------------------------------------------------------------ the worker
def worker(sweep_dir: str | Path, name: str) -> int:
    """Train (or resume) run `name` of the sweep, evaluate it, write its result.json; HELD_EXIT
    (and nothing done) when another process holds the run."""
    sweep_dir = Path(sweep_dir)
    plan = load_plan(sweep_dir)
    run = plan.run(name)
    try:
        with locks.hold(sweep_dir / name, "a sweep's worker"):
            return _work(sweep_dir, plan, run)
    except locks.FolderHeld as e:
        print(f"run {name} is held by process {e.pid or '?'} ({e.doing or 'unknown'}): skipped here", flush=True)
        return HELD_EXIT


def _work(sweep_dir: Path, plan: SweepPlan, run: RunPlan) -> int:
    from tirelay import interrupts
    from tirelay.train.config import TrainConfig, read_run_config
    from tirelay.train.divergence import Diverged
    from tirelay.train.experiments.run_eval import evaluate_run
    from tirelay.train.runner import train

    name, run_dir = run.name, sweep_dir / run.name
    if read_result(run_dir) is not None:
        print(f"run {name} is already finished ({run_dir / RESULT_NAME})")
        return 0
    check_run_folder(sweep_dir, run)
    t0 = time.time()
    try:
        if (run_dir / "config.toml").exists():  # the trainer's resume rule
            ckpt = run_dir / "checkpoint.pt"
            print(f"run {name}: " + (f"resuming from {ckpt}" if ckpt.exists() else
                                     f"no checkpoint yet; starting again from {run_dir / 'config.toml'}"),
                  flush=True)
            learner = train(run_dir, resume=True, progress=False)
        else:
            plan_file = sweep_dir / "plans" / f"{name}.toml"
            print(f"run {name}: training {plan_file} in {run_dir}", flush=True)
            env, table = read_run_config(plan_file)
            learner = train(run_dir, env, TrainConfig.from_saved(table), progress=False)
    except interrupts.Interrupted as e:  # the trainer kept what it could; the sweep, not train, resumes it
        raise interrupts.Interrupted(e.signum, f"run {name} stopped {e.where}; rerunning the sweep resumes it",
                                     e.where) from None
    except WriteFailed as e:  # the sweep, not `tirelay train`, goes on with it
        e.then = f"{e.once}, rerun the sweep: it resumes run {name}"
        raise
    except Diverged as e:  # the sweep plans the run's config: a lower rate is a change of the sweep file
        e.then = f"change them in the sweep file and run it into a new --out (run {name} as planned diverges again)"
        raise
    learner.close()  # its lane processes, if any
    print(f"run {name}: trained {learner.tc.seeds} replica(s) for {learner.env_steps:,} world-steps each "
          f"({learner.iteration} iterations)", flush=True)
    ev = plan.evaluate
    print(f"run {name}: evaluating on {ev['episodes']} fresh worlds per replica and setting", flush=True)
    evaluation = evaluate_run(run_dir, ev["episodes"], ev["deterministic"], ev["seed"], ev["at"],
                              ev.get("builtin", []))
    result = {"format": RESULT_FORMAT, "version": 1, "sweep": plan.name, "budget": plan.budget, "run": name,
              "label": run.label, "params": run.params, "evaluation": evaluation,
              "worker_wall_s": time.time() - t0,
              "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    try:
        atomic_write_json(run_dir / RESULT_NAME, json.loads(json.dumps(result, default=float)))
    except WriteFailed as e:
        e.kept = f"run {name} is trained (its checkpoint is intact)"
        e.then = f"{e.once}, rerun the sweep: it evaluates run {name} again and writes its result"
        raise
    r = evaluation["settings"][0]["across"]["return"]
    print(f"run {name}: finished; evaluated return {r['mean']:.2f} ± {r['ci95']:.2f} (95% CI over "
          f"{r['n']} seeds)", flush=True)
    return 0


# ------------------------------------------------------------------ launching workers
def _die_with_parent() -> None:  # runs in the child between fork and exec
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def worker_command(sweep_dir: Path, name: str) -> list[str]:
    return [sys.executable, "-m", "tirelay.cli", "sweep-run", str(sweep_dir), name]


def worker_env(jobs: int) -> dict[str, str]:
    """The worker's environment: torch on one thread, the simulator on cores / jobs threads,
    unless the caller set them. (Two torch threads on the 2-core development machine, while
    other jobs ran, made training 7-10x slower: the small MLPs gain nothing from a second
    thread and OpenMP threads stall when a core is taken.)"""
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("MKL_NUM_THREADS", "1")
    env.setdefault("TIRELAY_THREADS", str(max(1, (os.cpu_count() or 1) // max(1, jobs))))
    return env


def start_worker(sweep_dir: Path, name: str, jobs: int = 1) -> subprocess.Popen:
    path = Path(sweep_dir) / "logs" / f"{name}.log"
    with reporting_failure(path):
        log = open(path, "a")
        try:
            log.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} worker start (pid of sweep {os.getpid()})\n")
            log.flush()
        except OSError:
            log.close()
            raise
    try:
        return subprocess.Popen(worker_command(sweep_dir, name), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=worker_env(jobs), preexec_fn=_die_with_parent,
                                start_new_session=True)
    finally:
        log.close()  # the child holds its own descriptor


def run_worker_blocking(sweep_dir: str, name: str, jobs: int = 1) -> dict[str, Any]:
    """Run one worker to completion (what a Ray task does); its exit code and log tail. A
    KeyboardInterrupt (what `ray.cancel` raises in a task) is passed to the worker as SIGINT,
    and the worker is waited for: it stops at an iteration boundary with a checkpoint."""
    t0 = time.time()
    proc = start_worker(Path(sweep_dir), name, jobs)
    try:
        rc = proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait()
    return {"name": name, "rc": rc, "wall_s": time.time() - t0, "log_tail": log_tail(Path(sweep_dir), name)}


def log_tail(sweep_dir: Path, name: str, lines: int = 6) -> str:
    p = Path(sweep_dir) / "logs" / f"{name}.log"
    return "\n".join(p.read_text(errors="replace").splitlines()[-lines:]) if p.exists() else ""


def run_local(sweep_dir: Path, names: list[str], jobs: int, say=print) -> dict[str, int]:
    """Run workers for `names`, `jobs` at a time; {name: exit code}. On Ctrl-C or SIGTERM
    (inside `interrupts.deferred`), starts no more runs, passes the signal to the running
    workers once, waits for them and raises `Interrupted`."""
    from tirelay import interrupts

    pending, running, codes = list(names), {}, {}
    forwarded = None
    try:
        with interrupts.deferred():
            _run_local_loop(sweep_dir, pending, running, codes, jobs, say)
            forwarded = interrupts.requested()
    finally:
        for proc, _ in running.values():  # an exception here: stop the workers (their checkpoints are atomic)
            proc.terminate()
    if forwarded is not None:
        stopped = sorted(n for n, rc in codes.items() if rc in (128 + forwarded, -forwarded))
        raise interrupts.Interrupted(forwarded, f"interrupted: {len(stopped)} running run(s) stopped at a checkpoint"
                                                f"{' (' + ', '.join(stopped) + ')' if stopped else ''}; finished runs "
                                                f"are kept in {sweep_dir}/; rerun the same command to resume")
    return codes


def _run_local_loop(sweep_dir: Path, pending: list, running: dict, codes: dict, jobs: int, say) -> None:
    from tirelay import interrupts

    forwarded = False
    held: dict[str, int] = {}  # runs another process holds (another sweep's worker): name -> its PID
    waiting = False
    while pending or running or held:
        signum = interrupts.requested()
        if signum is not None and not forwarded:
            pending.clear()
            held.clear()  # theirs to finish
            for name, (proc, _) in running.items():
                proc.send_signal(signum)
                say(f"[stop]  {name}: passed {signal.Signals(signum).name}; waiting for its checkpoint")
            forwarded = True
        while pending and len(running) < jobs:
            name = pending.pop(0)
            pid = locks.holder(Path(sweep_dir) / name)
            if pid is not None:
                held[name] = pid
                say(f"[held]  {name}: process {pid or '?'} holds it; going on with the other runs")
                continue
            running[name] = (start_worker(sweep_dir, name, jobs), time.time())
            say(f"[start] {name}")
        for name, (proc, t0) in list(running.items()):
            rc = proc.poll()
            if rc is None:
                continue
            del running[name]
            if rc == HELD_EXIT:  # another process took it between the look above and the worker's lock
                held[name] = locks.holder(Path(sweep_dir) / name) or 0
                say(f"[held]  {name}: another process took it first; going on with the other runs")
                continue
            codes[name] = rc
            _say_done(say, sweep_dir, name, rc, time.time() - t0, forwarded)
        if held and not pending and not running:  # this sweep's own runs are done: wait for the held ones
            if not waiting:
                say(f"[wait]  {len(held)} run(s) held by other processes ({', '.join(held)}); waiting for them")
                waiting = True
            for name in list(held):
                if locks.holder(Path(sweep_dir) / name) is None:
                    del held[name]
                    if read_result(Path(sweep_dir) / name) is not None:
                        codes[name] = 0
                        say(f"[done]  {name} (by another process)")
                    else:  # its holder stopped before the end: it resumes here
                        pending.append(name)
                        say(f"[free]  {name}: its holder stopped before finishing; this sweep takes it up")
        time.sleep(0.2)


def run_ray(sweep_dir: Path, names: list[str], address: str, jobs: int | None, say=print) -> dict[str, int]:
    """Submit one Ray task per run to the cluster at `address`; {name: exit code}.

    The workers read and write `sweep_dir`: on a multi-node cluster it must be on a shared
    filesystem, and tirelay installed on every node. Ctrl-C or SIGTERM cancels the tasks
    gently (each passes SIGINT to its worker, which checkpoints), waits for them and raises
    `Interrupted`."""
    from tirelay import interrupts

    try:
        import ray
    except ImportError:
        raise SweepError("--ray needs the ray package, which is not installed here "
                         "(pip install 'tirelay[ray]'), or run locally with --jobs") from None
    connect_ray(ray, address)
    task = ray.remote(num_cpus=1, max_retries=0)(run_worker_blocking)
    limit = jobs or len(names)
    pending, refs, codes = list(names), {}, {}
    t_start, cancelled = {}, False
    try:
        with interrupts.deferred():
            while pending or refs:
                if interrupts.requested() is not None and not cancelled:
                    pending.clear()
                    for ref, name in refs.items():
                        ray.cancel(ref, force=False)  # KeyboardInterrupt in the task: its worker checkpoints
                        say(f"[stop]  {name}: cancelled; waiting for its checkpoint")
                    cancelled = True
                while pending and len(refs) < limit:
                    name = pending.pop(0)
                    refs[task.remote(str(Path(sweep_dir).resolve()), name, os.cpu_count() or 1)] = name
                    t_start[name] = time.time()
                    say(f"[submit] {name}")
                done, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
                for ref in done:
                    name = refs.pop(ref)
                    try:
                        rc = ray.get(ref)["rc"]
                    except Exception as e:  # a task the cluster lost (or cancelled): report it, carry on
                        say(f"[ray error] {name}: {type(e).__name__}: {str(e).splitlines()[0][:200]}")
                        rc = 1
                    codes[name] = rc
                    if rc == HELD_EXIT:
                        say(f"[held]  {name}: another process holds it; not run here")
                    else:
                        _say_done(say, sweep_dir, name, rc, time.time() - t_start[name], cancelled)
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        ray.shutdown()
    if cancelled:
        raise interrupts.Interrupted(interrupts.requested(), f"interrupted: the running Ray tasks were stopped; "
                                                             f"rerun the same command to resume ({sweep_dir}/)")
    return codes


def connect_ray(ray, address: str) -> None:
    """`ray.init(address)`, with one line that says what to do when it fails."""
    try:
        ray.init(address=address, log_to_driver=False)
    except Exception as e:  # Ray raises ConnectionError, AuthenticationError, RuntimeError, ...
        first = (str(e).strip().splitlines() or [""])[0][:160]
        kind = type(e).__name__
        if "auth" in kind.lower() or "auth" in first.lower() or "token" in first.lower():
            raise SweepError(f"Ray refused the connection to {address!r} ({kind}: token authentication): run "
                             "`ray get-auth-token` on the head node and export RAY_AUTH_TOKEN=<token> here, or "
                             "set RAY_AUTH_MODE=disabled on the cluster and here") from None
        raise SweepError(f"cannot connect to a Ray cluster at {address!r} ({kind}: {first}); start one with "
                         "`ray start --head` and pass the address it prints (e.g. 127.0.0.1:6379), or run "
                         "locally with --jobs") from None


def _say_done(say, sweep_dir: Path, name: str, rc: int, wall: float, stopping: bool = False) -> None:
    if rc == 0:
        say(f"[done]  {name} ({wall:.0f} s)")
    elif stopping and rc in (130, 143, -2, -15):
        say(f"[stopped] {name} ({wall:.0f} s); resumes from its checkpoint on the next run of the sweep")
    else:
        say(f"[FAILED] {name} (exit {rc}, {wall:.0f} s); last lines of logs/{name}.log:\n"
            + "\n".join("    " + line for line in log_tail(sweep_dir, name).splitlines()))


# ------------------------------------------------------------------ cost estimate
def estimate_seconds(plan: SweepPlan, run: RunPlan) -> float:
    """Rough wall seconds of one run on the development machine (see the constants above)."""
    tc, env = run.train, run.env
    rate = OFFPOLICY_WORLD_STEPS_PER_S if tc.get("algo") in OFFPOLICY_ALGOS else TRAIN_WORLD_STEPS_PER_S
    train = tc["seeds"] * tc["steps"] * (1 + env["n_uavs"]) / 4 / rate
    settings = 1 + sum(len(v) for v in plan.evaluate["at"].values())
    ev = tc["seeds"] * settings * plan.evaluate["episodes"] * env["max_steps"] / EVAL_WORLD_STEPS_PER_S
    return WORKER_START_S + train + ev
