"""Atomic file writes: a crash never leaves a half-written result behind, and a write that
fails (a full disk, a lost mount) removes its temp file and raises `WriteFailed`: one line
for people, to which the caller that knows adds what was kept and how to go on.
"""

from __future__ import annotations

import errno
import io
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any


class WriteFailed(OSError):
    """`path` could not be written (`error`: the OSError at the write). `kept` says what is intact
    and `then` how to go on; the caller that knows sets them (the trainer: its last checkpoint)."""

    def __init__(self, path: str | Path, error: OSError, kept: str = "", then: str = "") -> None:
        super().__init__(error.errno, error.strerror or str(error), str(path))
        self.path, self.error, self.kept, self.then = Path(path), error, kept, then

    @property
    def once(self) -> str:
        """When the command can go on: 'once there is space' for a full disk or quota."""
        return "once there is space" if self.errno in (errno.ENOSPC, errno.EDQUOT) else "once that is fixed"

    def __str__(self) -> str:
        why = self.error.strerror or str(self.error) or type(self.error).__name__
        parts = [f"could not write {self.path}: {why}", self.kept,
                 self.then or f"{self.once}, run the same command again"]
        return "; ".join(p for p in parts if p)


@contextmanager
def reporting_failure(path: str | Path):
    """An OSError in the body, writing `path`, as `WriteFailed` (one that is already passes)."""
    try:
        yield
    except WriteFailed:
        raise
    except OSError as e:
        raise WriteFailed(path, e) from None


def publish_mode(path) -> None:
    """Give a temp file (mkstemp makes it 0600) the mode a plain open() would have."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """`data` into `path` by a temp file and a rename: `path` holds the old bytes or the new ones.
    Any failure removes the temp file; an OSError is raised as `WriteFailed`."""
    path = Path(path)
    with reporting_failure(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            publish_mode(tmp)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def append_text(path: Path, text: str) -> None:
    """Append `text` to `path` whole or not at all: a failed write (`WriteFailed`) cuts the file
    back to its length before, so no half line is left for a reader or a resume."""
    path = Path(path)
    with reporting_failure(path):
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            start = os.lseek(fd, 0, os.SEEK_END)
            rest = memoryview(text.encode())
            try:
                while rest:  # unbuffered: nothing is left to flush after a failure
                    rest = rest[os.write(fd, rest):]
            except OSError:
                os.ftruncate(fd, start)  # frees space, so it succeeds on a full disk
                raise
        finally:
            os.close(fd)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def atomic_save_png(fig: Any, path: Path) -> None:
    """A matplotlib figure as a PNG, written atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
