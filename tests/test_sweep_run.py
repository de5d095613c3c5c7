"""Sweeps end to end on a tiny budget: they complete (also with --jobs 2 and on Ray), the
report holds every table and figure, and a sweep killed with -9 resumes without repeating
finished runs, with the same results as an uninterrupted sweep."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time

import pytest

from tirelay.train.experiments.report import AVERAGE_COLUMNS, ONSET_COLUMNS, PAPER_COLUMNS, TEST_COLUMNS

pytestmark = pytest.mark.slow  # whole sweeps in worker processes: ~5 min here

SWEEP = """
[sweep]
name = "tiny"
[env]
n_uavs = 2
n_ground = 3
max_steps = 20
[train]
worlds = 16
rollout_steps = 10
epochs = 1
hidden = 8
checkpoint_every = 2
[budget.tiny]
steps = 1600
seeds = 2
[[run]]
algo = "mixgreedy"
eps = 0.9
label = "MG"
[[run]]
algo = "mappo"
label = "MAPPO"
[evaluate]
episodes = 8
builtin = ["heuristic", "hover"]
[evaluate.at]
n_nfz = [5]
[paper]
average_reward = { MG = 43.42, MAPPO = 29.76 }
lead_over_mappo_pct = 45.9
decay_onset = { MG = 13, MAPPO = 9 }
"""
FIRST, SECOND = "algo=mixgreedy,eps=0.9", "algo=mappo"
# one simulator thread in every worker, so sweeps run with any --jobs give identical numbers
ENV = {**os.environ, "TIRELAY_THREADS": "1"}


def sweep_cmd(file, out, *extra):
    return [sys.executable, "-m", "tirelay.cli", "sweep", str(file), "--out", str(out), *extra]


def run_sweep(file, out, *extra, timeout=150):
    return subprocess.run(sweep_cmd(file, out, *extra), env=ENV, capture_output=True, text=True, timeout=timeout)


def evaluation(out, name):
    r = json.loads((out / name / "result.json").read_text())
    return r["evaluation"]["settings"]


def metrics_without_timing(out, name):
    import csv

    with open(out / name / "metrics.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in ("wall_s", "sps")} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("sweepfile") / "tiny.toml"
    p.write_text(textwrap.dedent(SWEEP))
    return p


@pytest.fixture(scope="module")
def finished(sweep_file, tmp_path_factory):
    """The tiny sweep, uninterrupted, two runs at once."""
    out = tmp_path_factory.mktemp("finished") / "tiny"
    res = run_sweep(sweep_file, out, "--jobs", "2")
    assert res.returncode == 0, res.stdout + res.stderr
    return out, res.stdout


def test_a_two_run_two_seed_sweep_completes_with_jobs_2(finished):
    out, stdout = finished
    for name in (FIRST, SECOND):
        for f in ("config.toml", "metrics.csv", "checkpoint.pt", "result.json"):
            assert (out / name / f).exists(), (name, f)
        settings = evaluation(out, name)
        assert [s["overrides"] for s in settings] == [{}, {"n_nfz": 5}]
        assert all(len(s["per_replica"]) == 2 for s in settings)  # one per seed
    assert "2/2 runs finished" in stdout


def test_built_in_policies_are_evaluated_on_the_same_worlds_at_every_setting(finished):
    from tirelay.config import RelayConfig
    from tirelay.policies import make_policy
    from tirelay.train.evaluate import EVAL_SEED, evaluate

    out, _ = finished
    plan = json.loads((out / "sweep.json").read_text())
    env = plan["runs"][0]["env"]
    for setting in evaluation(out, SECOND):
        assert list(setting["builtin"]) == ["heuristic", "hover"]
        cfg = RelayConfig.from_dict({**env, **setting["overrides"]})
        want = evaluate(cfg, lambda s: make_policy("heuristic", cfg, seed=s), 8, EVAL_SEED).summary()
        assert setting["builtin"]["heuristic"]["return"]["mean"] == pytest.approx(want["return"]["mean"], rel=1e-9)
        assert setting["builtin"]["hover"]["p_hover"]["mean"] == 1.0


def test_the_report_has_every_table_column_and_figure(finished, tmp_path):
    out, _ = finished
    from tirelay.cli import main

    assert main(["report", str(out), "--out", str(tmp_path)]) == 0
    text = (tmp_path / "report.md").read_text()
    for col in AVERAGE_COLUMNS + TEST_COLUMNS + PAPER_COLUMNS + ONSET_COLUMNS:
        assert col in text, col
    for section in ("## Definitions", "### Average reward", "### Tests against MAPPO", "### Against the paper",
                    "### Generalisation over n_nfz", "### Outcomes in evaluation", "### Reward terms"):
        assert section in text, section
    assert "Kendall" in text
    assert "| heuristic (built-in) |" in text and "| hover (built-in) |" in text
    for fig in ("learning_curves", "reward_terms", "generalisation_over_n_nfz", "outcomes_by_setting"):
        png = tmp_path / f"tiny_{fig}.png"
        assert png.exists() and png.stat().st_size > 5000, fig
        assert f"]({png.name})" in text


def _lock_is_free(out, name) -> bool:
    from tirelay import locks

    return locks.holder(out / name) is None


def test_kill_9_then_rerun_skips_finished_runs_and_resumes_the_rest(sweep_file, finished, tmp_path):
    out = tmp_path / "tiny"
    proc = subprocess.Popen(sweep_cmd(sweep_file, out), env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    ckpt, result = out / SECOND / "checkpoint.pt", out / SECOND / "result.json"
    deadline = time.monotonic() + 120
    while not ckpt.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)  # the second run has a checkpoint, and has not finished
    proc.wait()
    assert ckpt.exists() and not result.exists(), "the kill came too late or too early"
    first = out / FIRST / "result.json"
    before = (first.stat().st_mtime_ns, first.read_bytes())
    deadline = time.monotonic() + 10  # the worker dies with the sweep (no orphan keeps training)
    while not _lock_is_free(out, SECOND) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _lock_is_free(out, SECOND)
    assert not result.exists()

    res = run_sweep(sweep_file, out)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (first.stat().st_mtime_ns, first.read_bytes()) == before  # not repeated, not rewritten
    assert f"[start] {FIRST}" not in res.stdout and f"[start] {SECOND}" in res.stdout
    assert (out / "logs" / f"{FIRST}.log").read_text().count("worker start") == 1
    assert "resuming from" in (out / "logs" / f"{SECOND}.log").read_text()
    ref, _ = finished  # the resumed run ends exactly where the uninterrupted one did
    assert metrics_without_timing(out, SECOND) == metrics_without_timing(ref, SECOND)
    for name in (FIRST, SECOND):
        assert evaluation(out, name) == evaluation(ref, name)
    again = run_sweep(sweep_file, out)  # a third time: nothing left to do
    assert "[start]" not in again.stdout and again.returncode == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_the_workers_at_a_checkpoint_and_a_rerun_resumes(sig, sweep_file, finished, tmp_path):
    out = tmp_path / "tiny"
    # its own session, as a shell gives a foreground job: Ctrl-C goes to the whole group
    proc = subprocess.Popen(sweep_cmd(sweep_file, out), env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    ckpt = out / SECOND / "checkpoint.pt"
    deadline = time.monotonic() + 120
    while not ckpt.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert ckpt.exists() and proc.poll() is None, "the signal came too late"
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # a terminal's Ctrl-C: the workers, in sessions of their own, get it once
    else:
        proc.send_signal(sig)  # a process manager's SIGTERM to the sweep alone
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, stdout + stderr
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == (
        f"tirelay sweep: interrupted: 1 running run(s) stopped at a checkpoint ({SECOND}); finished runs are kept "
        f"in {out}/; rerun the same command to resume")
    assert _lock_is_free(out, SECOND)  # the worker is gone, not orphaned
    log = (out / "logs" / f"{SECOND}.log").read_text()
    assert "Traceback" not in log
    assert re.search(rf"tirelay sweep-run: run {re.escape(SECOND)} stopped (at iteration \d+ \([\d,]+ world-steps\)|"
                     r"after the last iteration \(the run is complete\)); rerunning the sweep resumes it\n", log), log
    assert not (out / SECOND / "result.json").exists()

    res = run_sweep(sweep_file, out)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"[start] {FIRST}" not in res.stdout and "resuming from" in (out / "logs" / f"{SECOND}.log").read_text()
    ref, _ = finished
    assert metrics_without_timing(out, SECOND) == metrics_without_timing(ref, SECOND)
    assert evaluation(out, SECOND) == evaluation(ref, SECOND)


def test_a_rerun_into_a_folder_of_another_budget_is_refused(sweep_file, finished, tmp_path):
    out, _ = finished
    changed = tmp_path / "tiny.toml"
    changed.write_text(sweep_file.read_text().replace("steps = 1600", "steps = 4800"))
    res = run_sweep(changed, out, "--dry-run")
    assert res.returncode == 2
    assert "steps is 1600 there, this sweep plans 4800" in res.stderr


def test_a_crashing_run_is_reported_and_the_others_still_finish(sweep_file, tmp_path):
    short = tmp_path / "short.toml"
    short.write_text(sweep_file.read_text().replace("steps = 1600", "steps = 160"))
    out = tmp_path / "tiny"
    (out / FIRST).mkdir(parents=True)
    (out / FIRST / "notes.txt").write_text("not the trainer's")  # its worker refuses to clear the folder
    res = run_sweep(short, out)
    assert res.returncode == 1
    assert f"[FAILED] {FIRST}" in res.stdout and "notes.txt" in res.stdout  # with the log's last lines
    assert (out / SECOND / "result.json").exists()
    assert "1/2 runs finished" in res.stdout


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster():
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]'): the --ray path is untested")
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths have a length limit
    log = open(os.path.join(temp, "head.log"), "w")
    head = subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", "--head", f"--port={port}",
                             "--num-cpus=2", "--include-dashboard=false", f"--temp-dir={temp}",
                             "--disable-usage-stats", "--block"], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True, env={**ENV, "RAY_USAGE_STATS_ENABLED": "0"})
    try:
        deadline = time.monotonic() + 90
        while "Ray runtime started" not in open(log.name).read():
            assert head.poll() is None and time.monotonic() < deadline, open(log.name).read()[-2000:]
            time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:  # the test started the cluster: stop exactly its process group, and remove its files
        try:
            os.killpg(head.pid, signal.SIGTERM)
            head.wait(timeout=2)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        log.close()
        shutil.rmtree(temp, ignore_errors=True)


def test_the_ray_path_runs_the_sweep_on_a_local_cluster(sweep_file, finished, ray_cluster, tmp_path):
    out = tmp_path / "tiny"
    res = run_sweep(sweep_file, out, "--ray", ray_cluster, timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "[submit]" in res.stdout
    ref, _ = finished
    for name in (FIRST, SECOND):
        assert evaluation(out, name) == evaluation(ref, name)
