"""MAPPO's lanes in worker processes: each lane steps its own slice of the worlds in the rollout
and does its share of the update (its own members, or its part of every minibatch's rows), on one
torch thread, in its own process.

Threads of one process share Python's lock, and every Taichi launch holds it throughout
(docs/engineering.md, "Lanes in processes"); processes share nothing but memory. With `lanes`
L >= 2 (`--threads L`, `TrainConfig.lanes_in = "processes"`, POSIX systems) the main process is
lane 0 and starts L - 1 workers (`python -m tirelay.train.learners.lanes`):

- Memory: one file mapped by every lane (`SharedBlock`, in /dev/shm where it exists) holds the
  rollout buffers, the episode records, the training batch, every parameter (main writes them
  after each Adam step, or each lane its own members'), and for each worker its minibatch rows and
  its gradients (rows) or its members' Adam moments (members), and a copy of its env's state (for
  checkpoints).
- Rollout: main draws every random number of the iteration (as with one lane), then every lane
  steps worlds j0..j1-1 of each replica (its own `RelayEnv(..., first_world=j0)`: the same worlds,
  bit for bit, as in one env) with the same policy, into its columns of the shared buffers.
- Update: by default each lane trains its own members of the population (actors and critics) on
  every row, clips and steps them itself, and the lanes meet once per update (`member_lanes.py`: the
  same bits as one thread); else (`lane_split = "rows"`, or members that do not split evenly) each
  minibatch's rows are split in L parts as for thread lanes (`MAPPO._minibatch_grads`); worker k
  computes part k into its gradient slot, main sums the parts in part order: the same bits as thread
  lanes (tests/test_train_lane_processes.py).
- Messages: one JSON line each way per command (`collect`, `update`, `grads`, `save_env`, `load_env`) over
  the worker's stdin and a private copy of its stdout; closing its stdin stops it. A worker ignores Ctrl-C (its
  own session; main stops at an iteration boundary and checkpoints) and exits when main's end of
  the pipe closes, so no worker outlives its learner. A worker's error comes back as its traceback,
  raised in main as `LaneError`.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import weakref

import torch

_ALIGN = 64  # bytes: every tensor of the block starts on a cache line
_DTYPES = {"float32": torch.float32, "int64": torch.int64, "bool": torch.bool, "uint8": torch.uint8,
           "int32": torch.int32}
STARTUP_TIMEOUT_S = 600.0  # a worker compiles nothing when main's kernels are cached, but may on a cold cache


class LaneError(RuntimeError):
    """A lane process failed or exited; the message carries its traceback or exit status."""


def dtype_name(dtype: torch.dtype) -> str:
    for name, d in _DTYPES.items():
        if d == dtype:
            return name
    raise ValueError(f"no shared block dtype for {dtype}")


class SharedBlock:
    """Named tensors in one memory-mapped file that every lane maps: the same `specs` (name,
    shape, dtype name) give the same tensors in every process. `path=None` creates the file."""

    def __init__(self, specs: list[tuple[str, tuple[int, ...], str]], path: str | None = None) -> None:
        self.specs = [(name, tuple(int(n) for n in shape), dt) for name, shape, dt in specs]
        offsets, total = [], 0
        for _, shape, dt in self.specs:
            offsets.append(total)
            nbytes = _DTYPES[dt].itemsize * max(1, math.prod(shape))
            total += -(-nbytes // _ALIGN) * _ALIGN
        self.owner = path is None
        if path is None:
            folder = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
            fd, path = tempfile.mkstemp(prefix="tirelay-lanes-", dir=folder)
            try:
                os.ftruncate(fd, total)
            finally:
                os.close(fd)
        self.path = path
        raw = torch.from_file(path, shared=True, size=total, dtype=torch.uint8)
        self.tensors: dict[str, torch.Tensor] = {}
        for (name, shape, dt), off in zip(self.specs, offsets):
            dtype = _DTYPES[dt]
            n = math.prod(shape)
            self.tensors[name] = raw[off:off + dtype.itemsize * n].view(dtype).view(shape)

    def __getitem__(self, name: str) -> torch.Tensor:
        return self.tensors[name]

    def unlink(self) -> None:
        """Remove the file's name (the mappings stay valid until every lane has closed them)."""
        if self.owner:
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass


class _Worker:
    """Main's handle on one lane process."""

    def __init__(self, lane: int, setup: dict) -> None:
        self.lane = lane
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)  # it imports what this process imports
        env["TIRELAY_THREADS"] = "1"  # Taichi's threads in the worker: one core per lane
        env.setdefault("OMP_NUM_THREADS", "1")
        self.proc = subprocess.Popen([sys.executable, "-m", "tirelay.train.learners.lanes"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, start_new_session=True)
        self._pending = b""  # what has been read of the reply pipe past the last full line
        self.cpu_s = 0.0  # CPU seconds the worker has used, as of its last reply
        self.send(setup)

    def send(self, msg: dict) -> None:
        try:
            self.proc.stdin.write((json.dumps(msg) + "\n").encode())
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise LaneError(self._exited()) from None

    def receive(self, timeout: float | None = None) -> dict:
        """The worker's reply; LaneError if it reports an error, exits, or `timeout` passes."""
        start = time.monotonic()
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._pending:
            ready, _, _ = select.select([fd], [], [], 1.0)
            if ready:
                chunk = os.read(fd, 1 << 16)
                if not chunk:
                    raise LaneError(self._exited())
                self._pending += chunk
            elif self.proc.poll() is not None:
                raise LaneError(self._exited())
            elif timeout is not None and time.monotonic() - start > timeout:
                raise LaneError(f"update lane {self.lane} (process {self.proc.pid}) did not answer in {timeout:.0f} s")
        line, self._pending = self._pending.split(b"\n", 1)
        reply = json.loads(line)
        if not reply.get("ok"):
            raise LaneError(f"update lane {self.lane} (process {self.proc.pid}) failed:\n{reply.get('error')}")
        self.cpu_s = float(reply.get("cpu_s", self.cpu_s))
        return reply

    def _exited(self) -> str:
        code = self.proc.wait(timeout=5) if self.proc.poll() is None else self.proc.returncode
        return (f"update lane {self.lane} (process {self.proc.pid}) exited with status {code}; "
                "its messages, if any, are above (--set lanes_in=threads keeps the lanes in this process)")


def _stop(workers: list[_Worker], block: SharedBlock) -> None:
    for w in workers:
        if w.proc.poll() is None:
            try:
                w.proc.stdin.close()  # EOF: the worker exits
            except OSError:
                pass
    for w in workers:
        try:
            w.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            w.proc.kill()
            w.proc.wait()
        try:
            w.proc.stdout.close()
        except OSError:
            pass
    block.unlink()


class LaneWorkers:
    """Main's side: starts lanes 1..L-1 with `setup` (what `worker_main` needs to build its lane),
    sends them commands and collects their replies."""

    def __init__(self, owner, lanes: int, setup: dict, block: SharedBlock) -> None:
        self.workers: list[_Worker] = []
        try:
            for k in range(1, lanes):
                self.workers.append(_Worker(k, {**setup, "lane": k, "block": block.path, "specs": block.specs}))
            for w in self.workers:
                w.receive(timeout=STARTUP_TIMEOUT_S)
        except BaseException:
            _stop(self.workers, block)
            raise
        block.unlink()  # every lane has mapped it: the name is no longer needed
        self._finalizer = weakref.finalize(owner, _stop, self.workers, block)

    def send(self, lane: int, msg: dict) -> None:
        self.workers[lane - 1].send(msg)

    def receive(self, lane: int) -> dict:
        return self.workers[lane - 1].receive()

    def call_all(self, msg: dict) -> list[dict]:
        for w in self.workers:
            w.send(msg)
        return [w.receive() for w in self.workers]

    def cpu_seconds(self) -> float:
        """CPU seconds the workers have used (as of their last replies)."""
        return sum(w.cpu_s for w in self.workers)

    def close(self) -> None:
        self._finalizer()


# ------------------------------------------------------------------ the worker process
def worker_main() -> None:
    """A lane process: build the lane from the first message, then answer commands until EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # main handles Ctrl-C and stops at an iteration boundary
    replies = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # anything printed goes to stderr, never into the reply pipe
    sys.stdout = sys.stderr
    torch.set_num_threads(1)
    from tirelay.train.allocator import keep_freed_memory

    keep_freed_memory()

    def reply(**kw) -> None:
        replies.write(json.dumps({"ok": True, "cpu_s": time.process_time(), **kw}) + "\n")

    lane = None
    for line in sys.stdin:
        msg = json.loads(line)
        try:
            if lane is None:
                lane = _build_lane(msg)
                reply()
                continue
            reply(**lane.lane_command(msg["cmd"], msg))
        except Exception:
            replies.write(json.dumps({"ok": False, "error": traceback.format_exc()}) + "\n")


def _build_lane(setup: dict):
    from tirelay.config import RelayConfig
    from tirelay.train.config import TrainConfig
    from tirelay.train.learners.mappo import MAPPO

    block = SharedBlock(setup["specs"], path=setup["block"])
    return MAPPO(RelayConfig.from_dict(setup["env_config"]), TrainConfig.from_dict(setup["tc"]),
                 lanes=setup["lanes"], processes=True, _worker=(setup["lane"], block))


if __name__ == "__main__":
    worker_main()
