"""A full disk at any write (the run's config, checkpoint, metrics row, learning curve, a sweep's
result.json, the report, a video, --json) stops the command with one line: what could not be
written and where, the last checkpoint that is intact, and the command that goes on once there
is space; exit 1, and no temp file left behind. The disk fills up by injection: the writes of one
file fail with ENOSPC after some of them succeeded."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from tirelay.cli import main
from tirelay.io import WriteFailed, append_text, atomic_write_text
from tirelay.train.checkpoint import load_checkpoint

SMALL = ["--set", "n_uavs=2", "--set", "n_ground=3", "--set", "max_steps=10"]
TINY = ["--worlds", "8", "--rollout-steps", "5", "--epochs", "1", "--hidden", "8", "--no-progress"]
FULL = os.strerror(errno.ENOSPC)


@pytest.fixture
def disk_full(monkeypatch):
    """disk_full(name, after=0): writing a file called `name` (or its temp file) fails with ENOSPC
    once `after` writes of it went through (an atomic write counts at its fsync, an append at its
    os.write)."""
    real_fsync, real_write = os.fsync, os.write
    state = {"name": None, "left": 0}

    def due(fd) -> bool:
        try:
            name = Path(os.readlink(f"/proc/self/fd/{fd}")).name
        except OSError:
            return False
        if state["name"] is None or not (name == state["name"] or name.startswith(f".{state['name']}.")):
            return False
        if state["left"] > 0:
            state["left"] -= 1
            return False
        return True

    def fsync(fd):
        if due(fd):
            raise OSError(errno.ENOSPC, FULL)
        return real_fsync(fd)

    def write(fd, data):
        if due(fd):
            raise OSError(errno.ENOSPC, FULL)
        return real_write(fd, data)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "write", write)

    def arm(name: str, after: int = 0) -> None:
        state.update(name=name, left=after)

    return arm


def stop_line(capsys) -> list[str]:
    """The command's stderr after its start-up line: what it said when it stopped."""
    lines = capsys.readouterr().err.strip().splitlines()
    return [x for x in lines if "loading torch and Taichi" not in x]


def temp_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if ".tmp" in p.name)


def test_an_atomic_write_that_fails_keeps_the_old_file_and_no_temp(disk_full, tmp_path):
    path = tmp_path / "result.json"
    atomic_write_text(path, "old\n")
    disk_full("result.json")
    with pytest.raises(WriteFailed) as e:
        atomic_write_text(path, "new\n")
    assert e.value.errno == errno.ENOSPC and e.value.path == path
    assert str(e.value) == f"could not write {path}: {FULL}; once there is space, run the same command again"
    assert path.read_text() == "old\n" and temp_files(tmp_path) == []


def test_an_append_that_fails_half_way_leaves_the_file_as_it_was(monkeypatch, tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("iteration,seed\n1,0\n")
    real_write, calls = os.write, []

    def half_then_full(fd, data):  # the disk fills up in the middle of the row
        calls.append(len(data))
        if len(calls) == 1:
            return real_write(fd, bytes(data)[:3])
        raise OSError(errno.ENOSPC, FULL)

    monkeypatch.setattr(os, "write", half_then_full)
    with pytest.raises(WriteFailed):
        append_text(path, "2,0\n3,0\n")
    monkeypatch.undo()
    assert path.read_text() == "iteration,seed\n1,0\n"  # no half row for a reader or a resume


# (file that fills the disk, writes of it that still go through, iteration of the intact checkpoint)
# in a 10-iteration run with checkpoints at 0 (before the first update), 2, 4, ... 10
TRAIN_WRITES = [("config.toml", 0, None), ("checkpoint.pt", 2, 2), ("metrics.csv", 4, 2),
                ("learning_curve.png", 0, 10)]


@pytest.mark.parametrize("name,after,intact", TRAIN_WRITES, ids=[w[0] for w in TRAIN_WRITES])
def test_a_full_disk_in_training_stops_with_one_line_and_the_last_checkpoint_intact(
        name, after, intact, disk_full, tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--algo", "mappo", "--steps", "400", "--checkpoint-every", "2", "--eval-every", "0",
            "--out", str(out), *TINY, *SMALL]
    disk_full(name, after)
    assert main(argv) == 1
    if intact is None:  # nothing of the run was written: the same command starts it
        then = "once there is space, run the same command again"
        assert stop_line(capsys) == [f"tirelay train: error: could not write {out / name}: {FULL}; {then}"]
    else:
        assert stop_line(capsys) == [
            f"tirelay train: error: could not write {out / name}: {FULL}; the last checkpoint, at iteration "
            f"{intact}, is intact in {out / 'checkpoint.pt'}; once there is space, continue with: tirelay train "
            f"--out {out} --resume"]
        assert load_checkpoint(out)["learner"]["iteration"] == intact
        lines = (out / "metrics.csv").read_text().splitlines()
        assert {line.count(",") for line in lines} == {lines[0].count(",")}  # whole rows only
    assert temp_files(out) == []
    disk_full(None)  # space again: the command it named goes on
    again = ["train", "--out", str(out), "--resume", "--no-progress"] if intact is not None else argv
    assert main(again) == 0
    assert load_checkpoint(out)["learner"]["iteration"] == 10


SWEEP = """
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
steps = 80
seeds = 1
[evaluate]
episodes = 4
"""


def test_a_full_disk_at_a_sweeps_result_then_at_its_report(disk_full, tmp_path, capsys):
    from tirelay.train.experiments.sweep import plan_sweep
    from tirelay.train.experiments.sweep_exec import prepare_sweep_dir

    file = tmp_path / "one.toml"
    file.write_text(SWEEP)
    out = tmp_path / "one"
    plan = plan_sweep(file)
    prepare_sweep_dir(out, plan)
    run = plan.runs[0].name
    disk_full("result.json")
    assert main(["sweep-run", str(out), run]) == 1
    assert stop_line(capsys)[-1] == (
        f"tirelay sweep-run: error: could not write {out / run / 'result.json'}: {FULL}; run {run} is trained (its "
        f"checkpoint is intact); once there is space, rerun the sweep: it evaluates run {run} again and writes its "
        "result")
    assert temp_files(out) == [] and not (out / run / "result.json").exists()
    disk_full(None)
    assert main(["sweep-run", str(out), run]) == 0 and (out / run / "result.json").exists()

    report = tmp_path / "report"
    disk_full("report.md")
    assert main(["report", str(out), "--out", str(report)]) == 1
    assert stop_line(capsys) == [f"tirelay report: error: could not write {report / 'report.md'}: {FULL}; once "
                                 "there is space, run the same command again"]
    assert temp_files(report) == []


def test_a_full_disk_while_a_video_is_written_leaves_no_file(monkeypatch, tmp_path, capsys):
    from tirelay.render import video

    def full(self, bgr):
        raise OSError(errno.ENOSPC, FULL)

    monkeypatch.setattr(video._OpenCVMp4v, "write", full)
    monkeypatch.setattr(video, "pyav_h264_available", lambda: False)
    path = tmp_path / "v.mp4"
    assert main(["render", "--policy", "heuristic", "--worlds", "1", "--steps", "3", "--size", "120",
                 "--out", str(path)]) == 1
    assert stop_line(capsys)[-1] == (f"tirelay render: error: could not write {path}: {FULL}; once there is space, "
                                     "run the same command again")
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_at_eval_json_is_one_line(disk_full, tmp_path, capsys):
    path = tmp_path / "eval.json"
    disk_full("eval.json")
    assert main(["eval", "--policy", "heuristic", "--episodes", "4", "--json", str(path)]) == 1
    assert stop_line(capsys)[-1] == (f"tirelay eval: error: could not write {path}: {FULL}; once there is space, "
                                     "run the same command again")
    assert list(tmp_path.iterdir()) == []
