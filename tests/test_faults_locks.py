"""Two processes on one run folder: the second refuses in one line that names the first's PID;
the lock dies with its holder (kill -9 leaves nothing stale); eval and render into a held run
folder refuse too. (Sweeps on one folder: tests/test_faults_sweeps.py.)"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from tirelay import locks
from tirelay.cli import main

SMALL = ["--set", "n_uavs=2", "--set", "n_ground=3", "--set", "max_steps=10"]
TINY = ["--worlds", "8", "--rollout-steps", "5", "--epochs", "1", "--hidden", "8", "--no-progress"]
ENV = {**os.environ, "TIRELAY_THREADS": "1"}
# A process that holds a folder the way `tirelay train` does, until it is killed (starts in ~0.1 s).
HOLDER = textwrap.dedent("""
    import sys, time
    from tirelay import locks
    with locks.hold(sys.argv[1], sys.argv[2]):
        print("held", flush=True)
        time.sleep(120)
""")


def refusal(folder, pid, doing) -> str:
    return (f"{folder} is in use by process {pid} ({doing}): one process writes a run folder at a time; wait for "
            f"it to finish or stop it (kill {pid}), then run this again")


@pytest.fixture
def held(tmp_path):
    """A run folder held by another process (killed at the end): (folder, its PID)."""
    folder = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder), "tirelay train"], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    yield folder, proc.pid
    proc.kill()
    proc.wait()


def wait_until(cond, proc, timeout=90.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_a_second_trainer_on_a_running_run_folder_refuses_naming_the_first(tmp_path, capsys):
    out = tmp_path / "run"
    first = subprocess.Popen([sys.executable, "-m", "tirelay.cli", "train", "--algo", "mappo", "--steps", "1e6",
                              "--out", str(out), "--checkpoint-every", "5", *TINY, *SMALL], env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: (out / "checkpoint.pt").exists(), first)  # it trains
        assert main(["train", "--out", str(out), "--resume", "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1] == f"tirelay train: error: {refusal(out, first.pid, 'tirelay train')}"
        assert main(["train", "--out", str(out), "--steps", "40", *TINY, *SMALL]) == 2  # not even a new run
        assert capsys.readouterr().err.strip().splitlines()[-1].startswith(f"tirelay train: error: {out} is in use")
    finally:
        first.kill()  # kill -9: the lock goes with it
        first.wait()
    assert locks.holder(out) is None
    with open(out / "metrics.csv", newline="") as f:  # one writer: each iteration once
        rows = [r["iteration"] for r in csv.DictReader(f)]
    assert rows == [str(i) for i in range(1, len(rows) + 1)]
    assert main(["train", "--out", str(out), "--resume", "--steps", "400", "--no-progress"]) == 0  # nothing stale


def test_the_lock_is_re_entrant_in_one_process_and_free_after(tmp_path):
    folder = tmp_path / "run"
    assert locks.holder(folder) is None and not folder.exists()  # asking creates nothing
    with locks.hold(folder, "a sweep's worker"):
        with locks.hold(folder, "tirelay train"):  # the trainer inside the worker
            assert locks.holder(folder) == os.getpid()
        assert locks.holder(folder) == os.getpid()
        assert (folder / locks.LOCK_NAME).read_text() == f"{os.getpid()} a sweep's worker\n"
    assert locks.holder(folder) is None


def test_another_holder_is_refused_with_its_pid_and_what_it_does(held):
    folder, pid = held
    assert locks.holder(folder) == pid
    with pytest.raises(locks.FolderHeld) as e:
        with locks.hold(folder, "tirelay train"):
            pass
    assert (e.value.pid, e.value.doing) == (pid, "tirelay train")
    assert str(e.value) == refusal(folder, pid, "tirelay train")


def test_kill_9_of_the_holder_leaves_no_stale_lock(tmp_path):
    folder = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder), "tirelay train"], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert locks.holder(folder) is None
    with locks.hold(folder, "tirelay train"):  # taken at once
        assert locks.holder(folder) == os.getpid()


@pytest.mark.parametrize("argv", [
    ["eval", "--policy", "heuristic", "--episodes", "8", "--json", "{d}/eval.json"],
    ["render", "--policy", "heuristic", "--worlds", "1", "--steps", "2", "--size", "120", "--out", "{d}/v.mp4"],
    ["render", "--policy", "heuristic", "--worlds", "1", "--steps", "2", "--size", "120", "--snapshot",
     "{d}/s.png"],
])
def test_eval_and_render_into_a_held_run_folder_refuse(argv, held, capsys):
    folder, pid = held
    assert main([a.format(d=folder) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"tirelay {argv[0]}: error: {refusal(folder, pid, 'tirelay train')}"
    assert sorted(p.name for p in folder.iterdir()) == [locks.LOCK_NAME]  # nothing written


def test_eval_into_a_free_run_folder_holds_it_while_it_writes(tmp_path, capsys):
    folder = tmp_path / "run"
    with locks.hold(folder, "tirelay train"):
        pass  # a run folder that nobody holds now
    assert main(["eval", "--policy", "heuristic", "--episodes", "8", "--json", str(folder / "eval.json")]) == 0
    assert (folder / "eval.json").exists()
    assert (folder / locks.LOCK_NAME).read_text().split(" ", 1)[1] == "tirelay eval --json\n"
