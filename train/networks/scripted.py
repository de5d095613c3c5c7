"""TorchScript for the update's hot functions, so that two update lanes run them at once.

A function compiled by `torch.jit.script` runs all its ops inside one call that releases
Python's lock (the GIL); the same ops called one by one from Python take the lock back after
every op, and two lanes' threads then wait on each other at every small op (docs/engineering.md,
"One call per chunk of work"). So the functions run in TorchScript only inside `lanes_calls()`,
which MAPPO's update lanes enter on each of their threads; everywhere else (one lane, rollouts,
evaluation, the off-policy learners' updates on intra-op threads) a thread has the interpreter to
itself and TorchScript's per-op cost, no lower than eager's, buys nothing (there it was no faster or
slower: `python docs/benchmarks/torchscript_ab.py`), so they run as Python.
The interpreter runs unoptimised (no autodiff subgraphs, no fusion: the graph executor's
`optimize` flag is off around each call, and it is thread-local), so every op is the eager op
and records its usual autograd node: forward and backward are bit for bit the eager ones.

`TIRELAY_TORCHSCRIPT=0` runs the plain Python functions instead (the same results, slower in
lanes); so does a torch without TorchScript.
"""

from __future__ import annotations

import contextlib
import os
import threading
import warnings
from typing import Callable, Iterator

import torch


_lanes = threading.local()  # .on: this thread is in an update lane (`lanes_calls`)


def torchscript_enabled() -> bool:
    """TorchScript is available and not turned off (TIRELAY_TORCHSCRIPT=0)."""
    return os.environ.get("TIRELAY_TORCHSCRIPT", "1") != "0" and hasattr(torch.jit, "script")


class Scripted:
    """`fn` compiled with TorchScript at its first call inside `lanes_calls()`, then called there
    with optimisation off; plain Python outside.

    The plain function stays available as `.python` (and is what runs when TorchScript is off or
    cannot compile it: a warning says so)."""

    instances: list["Scripted"] = []

    def __init__(self, fn: Callable) -> None:
        self.python = fn
        self.__name__, self.__doc__ = fn.__name__, fn.__doc__
        self._compiled: Callable | None = None
        self._lock = threading.Lock()
        Scripted.instances.append(self)

    def _compile(self) -> Callable:
        with self._lock:
            if self._compiled is None:
                self._compiled = self.python
                if torchscript_enabled():
                    try:
                        with warnings.catch_warnings():  # torch.jit.script is deprecated (still in torch 2.13)
                            warnings.simplefilter("ignore", DeprecationWarning)
                            self._compiled = torch.jit.script(self.python)
                    except Exception as err:  # a torch whose TorchScript cannot read it: same results, slower
                        warnings.warn(f"TorchScript could not compile {self.__name__} ({type(err).__name__}); "
                                      f"running it as Python", RuntimeWarning, stacklevel=3)
            return self._compiled

    def __call__(self, *args):
        if not in_lanes():
            return self.python(*args)
        fn = self._compiled or self._compile()
        if fn is self.python:
            return fn(*args)
        before = torch._C._get_graph_executor_optimize()
        torch._C._set_graph_executor_optimize(False)
        try:
            return fn(*args)
        finally:
            torch._C._set_graph_executor_optimize(before)


def in_lanes() -> bool:
    """This thread is inside `lanes_calls()` (an update lane on a thread)."""
    return getattr(_lanes, "on", False)


@contextlib.contextmanager
def lanes_calls() -> Iterator[None]:
    """Inside the block, on this thread, scripted functions run in TorchScript (update lanes)."""
    before = getattr(_lanes, "on", False)
    _lanes.on = True
    try:
        yield
    finally:
        _lanes.on = before


@contextlib.contextmanager
def python_only() -> Iterator[None]:
    """Run every scripted function as plain Python inside the block (tests, benchmarks)."""
    saved = [(f, f._compiled) for f in Scripted.instances]
    for f in Scripted.instances:
        f._compiled = f.python
    try:
        yield
    finally:
        for f, compiled in saved:
            f._compiled = compiled


def scripted(fn: Callable) -> Scripted:
    """Decorator: see `Scripted`. TorchScript reads the function's source and type annotations,
    so a scripted function takes tensors, lists of tensors, Optional tensors and plain scalars."""
    return Scripted(fn)
