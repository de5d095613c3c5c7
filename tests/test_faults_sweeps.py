"""Two sweeps on one sweep folder split its runs: no run is trained twice, every run is finished by
one of them, metrics.csv has each iteration once; a sweep skips a run someone else holds and,
once its own runs are done, waits for it (finished there, or taken up here when its holder
stopped without finishing)."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
import textwrap
import time

import pytest

from tirelay import locks

SWEEP = """
[sweep]
name = "split"
[env]
n_uavs = 2
n_ground = 3
max_steps = 10
[train]
algo = "mappo"
worlds = 8
rollout_steps = 5
epochs = 1
hidden = 8
eval_every = 0
[budget.tiny]
steps = 200
seeds = 1
[grid]
lr = [1e-3, 2e-3, 3e-3]
[evaluate]
episodes = 4
"""
NAMES = ["lr=0.001", "lr=0.002", "lr=0.003"]
ENV_VARS = {"TIRELAY_THREADS": "1"}
HOLDER = textwrap.dedent("""
    import sys, time
    from tirelay import locks
    with locks.hold(sys.argv[1], "a sweep's worker"):
        print("held", flush=True)
        time.sleep(120)
""")


def sweep(file, out):
    return subprocess.Popen([sys.executable, "-m", "tirelay.cli", "sweep", str(file), "--out", str(out)],
                            env={**os.environ, **ENV_VARS}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def iterations(out, name):
    with open(out / name / "metrics.csv", newline="") as f:
        return [int(r["iteration"]) for r in csv.DictReader(f)]


@pytest.fixture
def sweep_file(tmp_path):
    p = tmp_path / "split.toml"
    p.write_text(SWEEP)
    return p


def test_two_sweeps_on_one_folder_split_the_runs(sweep_file, tmp_path):
    out = tmp_path / "split"
    a = sweep(sweep_file, out)
    deadline = time.monotonic() + 60
    while not any(locks.holder(out / n) for n in NAMES):  # a's first worker holds its run
        assert a.poll() is None and time.monotonic() < deadline, a.communicate()
        time.sleep(0.02)
    b = sweep(sweep_file, out)
    out_a, _ = a.communicate(timeout=240)
    out_b, _ = b.communicate(timeout=240)
    assert a.returncode == 0 and b.returncode == 0, out_a + out_b
    trained_a, trained_b = (set(re.findall(r"\[done\]  (\S+) \(\d+ s\)", o)) for o in (out_a, out_b))
    assert trained_a and trained_b, out_a + out_b  # both did some
    assert not trained_a & trained_b and trained_a | trained_b == set(NAMES), out_a + out_b  # each run once
    assert "[held]" in out_b, out_b
    for name in NAMES:
        assert (out / name / "result.json").exists()
        assert iterations(out, name) == list(range(1, 6))  # 200 steps / 40: each iteration once
        log = (out / "logs" / f"{name}.log").read_text()
        assert log.count("training ") + log.count("resuming from") == 1, log  # trained by one worker
    assert "3/3 runs finished" in out_a + out_b


def test_a_sweep_skips_a_held_run_then_takes_it_up_when_its_holder_stops(sweep_file, tmp_path):
    two = tmp_path / "two.toml"
    two.write_text(SWEEP.replace("lr = [1e-3, 2e-3, 3e-3]", "lr = [1e-3, 2e-3]"))
    out = tmp_path / "split"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out / NAMES[0])], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    s = sweep(two, out)
    try:
        seen = []
        deadline = time.monotonic() + 120
        while not seen or "[wait]" not in seen[-1]:  # its own run done, it waits for the held one
            assert time.monotonic() < deadline, "".join(seen)
            seen.append(s.stdout.readline())
            assert seen[-1], "".join(seen)
    finally:
        holder.kill()  # the holder dies without finishing: the sweep takes the run up
        holder.wait()
    rest, _ = s.communicate(timeout=120)
    text = "".join(seen) + rest
    assert s.returncode == 0, text
    assert f"[held]  {NAMES[0]}: process {holder.pid} holds it; going on with the other runs" in text
    assert text.index(f"[done]  {NAMES[1]}") < text.index(f"[wait]  1 run(s) held by other processes ({NAMES[0]})")
    assert f"[free]  {NAMES[0]}: its holder stopped before finishing; this sweep takes it up" in text
    assert "2/2 runs finished" in text
    assert iterations(out, NAMES[0]) == list(range(1, 6))
