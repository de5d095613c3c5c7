"""Ctrl-C and SIGTERM to a real `tirelay train`: one line, exit 130 / 143, no traceback, a
loadable checkpoint, and `--resume` ends bit for bit where an uninterrupted run ends, at
whatever moment the signal came (start-up, mid-run, during a checkpoint write)."""

from __future__ import annotations

import csv
import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import torch

from tirelay.cli import main
from tirelay.train.checkpoint import load_checkpoint
from tirelay.train.runner import train

RUN = """
[env]
n_uavs = 2
n_ground = 3
max_steps = 12
[train]
algo = "mappo"
worlds = 16
rollout_steps = 8
epochs = 1
minibatches = 2
hidden = 8
steps = 38_400
checkpoint_every = 25
eval_every = 0
"""
ITERATIONS = 300  # steps / (worlds * rollout_steps)
ENV = {**os.environ, "TIRELAY_THREADS": "1"}
LINE = re.compile(r"tirelay train: interrupted at iteration (\d+) \(([\d,]+) world-steps\); checkpoint, metrics.csv "
                  r"and learning curve written; continue with: tirelay train --out (\S+) --resume")
# A `tirelay train` whose checkpoint writes announce themselves and take a while, so that a
# signal can be sent while one is being written.
SLOW_WRITES = textwrap.dedent("""
    import sys, time
    import tirelay.train.runner as runner
    real = runner.save_checkpoint
    def slow(*a, **k):
        print("WRITING CHECKPOINT", file=sys.stderr, flush=True)
        time.sleep(0.5)
        real(*a, **k)
    runner.save_checkpoint = slow
    from tirelay.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_s", "sps")} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def config_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "run.toml"
    p.write_text(RUN)
    return p


@pytest.fixture(scope="module")
def uninterrupted(config_file, tmp_path_factory):
    from tirelay.train.config import TrainConfig, read_run_config

    d = tmp_path_factory.mktemp("full") / "run"
    env, table = read_run_config(config_file)
    train(d, env, TrainConfig.from_dict(table), progress=False)
    return d


def start(argv, slow_writes=False):
    cmd = [sys.executable, "-c", SLOW_WRITES, *argv] if slow_writes else [sys.executable, "-m", "tirelay.cli", *argv]
    return subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(cond, proc, timeout=90.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def rows_written(run_dir):
    p = run_dir / "metrics.csv"
    return p.read_text().count("\n") - 1 if p.exists() else 0


def resume_and_compare(run_dir, uninterrupted):
    assert main(["train", "--out", str(run_dir), "--resume", "--no-progress"]) == 0
    assert metrics(run_dir) == metrics(uninterrupted)
    got, want = load_checkpoint(run_dir)["learner"], load_checkpoint(uninterrupted)["learner"]
    assert got["iteration"] == want["iteration"] == ITERATIONS
    for key in ("actor", "critic"):
        for (name, a), (_, b) in zip(got[key].items(), want[key].items(), strict=True):
            assert torch.equal(a, b), (key, name)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_run_keeps_a_checkpoint_and_resume_ends_as_an_uninterrupted_run(
        sig, config_file, uninterrupted, tmp_path):
    run_dir = tmp_path / "run"
    proc = start(["train", "--config", str(config_file), "--out", str(run_dir), "--no-progress"])
    at = random.Random(int(sig)).randint(3, 40)  # a row count before the first periodic checkpoint (25)
    wait_for(lambda: rows_written(run_dir) >= at, proc)
    time.sleep(random.Random(int(sig)).uniform(0, 0.05))  # and somewhere inside an iteration
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    m = LINE.fullmatch(last)
    assert m, last
    iteration = int(m.group(1))
    assert at <= iteration < ITERATIONS and m.group(3) == str(run_dir)
    assert load_checkpoint(run_dir)["learner"]["iteration"] == iteration  # written at the boundary
    assert rows_written(run_dir) == iteration and (run_dir / "learning_curve.png").exists()
    resume_and_compare(run_dir, uninterrupted)


@pytest.mark.slow
def test_a_signal_during_a_checkpoint_write_leaves_a_whole_checkpoint(config_file, uninterrupted, tmp_path):
    run_dir = tmp_path / "run"
    proc = start(["train", "--config", str(config_file), "--out", str(run_dir), "--no-progress"], slow_writes=True)
    seen = []
    # the second write (the first is the one before the first update)
    wait_for(lambda: seen.append(proc.stderr.readline()) or "".join(seen).count("WRITING CHECKPOINT") == 2, proc)
    proc.send_signal(signal.SIGTERM)  # in the middle of save_checkpoint at iteration 25
    out, err = proc.communicate(timeout=60)
    err = "".join(seen) + err
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert LINE.fullmatch(err.strip().splitlines()[-1]).group(1) == "25"
    assert load_checkpoint(run_dir)["learner"]["iteration"] == 25
    assert not [p for p in run_dir.iterdir() if p.name.endswith(".tmp")]
    resume_and_compare(run_dir, uninterrupted)


@pytest.mark.slow
def test_a_signal_before_the_first_checkpoint_then_resume_starts_the_run_again(config_file, uninterrupted, tmp_path):
    run_dir = tmp_path / "run"
    proc = start(["train", "--config", str(config_file), "--out", str(run_dir), "--no-progress"])
    wait_for(lambda: (run_dir / "config.toml").exists(), proc)  # the folder exists; no iteration has finished
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (f"tirelay train: interrupted before the first checkpoint of {run_dir}; "
                                            f"start it again with: tirelay train --out {run_dir} --resume")
    assert not (run_dir / "checkpoint.pt").exists()
    resume_and_compare(run_dir, uninterrupted)  # no dead end: the saved config starts again


@pytest.mark.slow
def test_a_second_signal_exits_at_once_without_a_traceback(config_file, tmp_path):
    run_dir = tmp_path / "run"
    proc = start(["train", "--config", str(config_file), "--out", str(run_dir), "--no-progress"], slow_writes=True)
    seen = []
    wait_for(lambda: seen.append(proc.stderr.readline()) or "WRITING CHECKPOINT" in seen[-1], proc)
    proc.send_signal(signal.SIGINT)  # the first waits for the write (0.5 s) ...
    time.sleep(0.1)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)  # ... the second does not
    out, err = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 0.4
    assert proc.returncode == 130
    assert "Traceback" not in err and "SIGINT again: exiting now" in err
    ckpt = run_dir / "checkpoint.pt"
    assert not ckpt.exists() or load_checkpoint(ckpt)  # never half-written


def test_resume_of_a_folder_without_config_or_checkpoint_is_one_clear_line(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    assert main(["train", "--out", str(tmp_path / "run"), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"tirelay train: error: nothing to resume in {tmp_path / 'run'}: no checkpoint.pt and no "
                       "config.toml (start a new run without --resume)")


@pytest.mark.parametrize("argv", [
    ["rollout", "--worlds", "64", "--steps", "1e6", "--json", "{d}/r.json"],
    ["eval", "--policy", "heuristic", "--episodes", "1e6", "--json", "{d}/e.json"],
    ["render", "--worlds", "1", "--steps", "1e5", "--size", "120", "--out", "{d}/v.mp4"],
    ["calibrate", "--worlds", "65536", "--json", "{d}/c.json"],
])
@pytest.mark.slow
def test_other_commands_stop_at_once_with_one_line_and_write_nothing(argv, tmp_path):
    proc = start([a.format(d=tmp_path) for a in argv])
    assert "loading torch and Taichi" in proc.stderr.readline()  # the handler is in place from here on
    time.sleep(random.Random(" ".join(argv)).uniform(0.5, 4.0))  # importing, compiling or working
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == f"tirelay {argv[0]}: interrupted; nothing was written"
    assert list(tmp_path.iterdir()) == []  # no result, no temp file
