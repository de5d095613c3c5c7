"""One writer per folder: an advisory lock that the OS releases when its holder dies.

`hold(folder, doing)` takes an exclusive `fcntl.flock` on `folder/run.lock` and writes the
holder's PID and what it does into it. The lock belongs to the open file, so a process that
ends any way (kill -9 included) leaves no stale lock: the file stays, the lock goes with the
process, and the next holder overwrites the PID. A second holder refuses at once with
`FolderHeld`, which names the PID it found. Within one process `hold` is re-entrant: the
sweep's worker holds its run folder and the trainer it calls holds it again.

`tirelay train`, a sweep's worker, and `eval --json` / `render` writing into a run folder all
hold it; `holder(folder)` asks without taking it (a sweep uses it to skip runs held elsewhere).
"""

from __future__ import annotations

import fcntl
import os
import time
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = "run.lock"
# How long `hold` retries before it refuses: long enough for another process's `holder`
# probe (it takes the lock shared for a moment), short enough to refuse at once for people.
PROBE_WAIT_S = 0.5


class FolderHeld(ValueError):
    """The folder is held by another process (its PID is `pid`, 0 where it could not be read)."""

    def __init__(self, folder: Path, pid: int, doing: str) -> None:
        who = f"process {pid}" if pid else "another process"
        what = f" ({doing})" if doing else ""
        super().__init__(f"{folder} is in use by {who}{what}: one process writes a run folder at a time; "
                         f"wait for it to finish or stop it{f' (kill {pid})' if pid else ''}, then run this again")
        self.folder, self.pid, self.doing = folder, pid, doing


_held: dict[Path, object] = {}  # lock file -> its open file, for the locks this process holds


def lock_path(folder: str | Path) -> Path:
    return Path(folder) / LOCK_NAME


@contextmanager
def hold(folder: str | Path, doing: str):
    """Hold `folder` (created if absent) for the body; `FolderHeld` if another process holds it.
    `doing` says what this process does there, for the refusal another process prints."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = lock_path(folder).resolve()
    if key in _held:  # held already by an outer `hold` of this process, which releases it
        yield
        return
    f = open(key, "a+")  # not inherited by the processes this one starts (O_CLOEXEC)
    try:
        _acquire(f, folder)
        try:  # a full disk must not stop the lock, only the writes that follow
            f.seek(0)
            f.truncate()
            f.write(f"{os.getpid()} {doing}\n")
            f.flush()
        except OSError:
            pass
    except BaseException:
        f.close()
        raise
    _held[key] = f
    try:
        yield
    finally:
        del _held[key]
        f.close()  # closing the file releases the lock


def _acquire(f, folder: Path) -> None:
    deadline = time.monotonic() + PROBE_WAIT_S
    while True:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() >= deadline:
                pid, doing = _read_holder(lock_path(folder))
                raise FolderHeld(folder, pid, doing) from None
            time.sleep(0.02)


def holder(folder: str | Path) -> int | None:
    """The PID of the process that holds `folder` (this one's own included; 0 if it could not be
    read), or None when no process holds it. Creates nothing."""
    path = lock_path(folder)
    try:
        if path.resolve() in _held:
            return os.getpid()
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # shared: two probes never refuse each other
        except BlockingIOError:
            return _read_holder(path)[0]
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def refuse_if_held(folder: str | Path) -> None:
    """Raise FolderHeld when another process holds `folder` (a check before any work: the command
    that goes on still takes the lock itself with `hold`)."""
    pid = holder(folder)
    if pid is not None and pid != os.getpid():
        raise FolderHeld(Path(folder), pid, _read_holder(lock_path(folder))[1] if pid else "")


def _read_holder(path: Path) -> tuple[int, str]:
    """(PID, what it does) from a held lock file; the holder writes them just after taking it."""
    for _ in range(10):
        try:
            pid, _, doing = path.read_text().strip().partition(" ")
            return int(pid), doing
        except (OSError, ValueError):
            time.sleep(0.02)
    return 0, ""
