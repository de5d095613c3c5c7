"""Ctrl-C and SIGTERM as requests to stop, not tracebacks.

`tirelay.cli.main` installs one handler for SIGINT and SIGTERM. What a signal does depends
on where it lands:
- inside `deferred()` (the training loop, a sweep waiting on its workers) it only records
  the request; the code polls `requested()` at its next safe point (an iteration boundary),
  writes what it must and raises `Interrupted` itself;
- anywhere else it raises `Interrupted` at once, abandoning the work (results are written
  atomically, so nothing half-written is left). Should library code swallow that exception
  (a broad `except` inside an import or a compiler), a watchdog ends the process
  GRACE_S seconds later with the same one line, still without a traceback.
A second signal exits the process at once (`os._exit`), still without a traceback; files
are only ever replaced by rename, so none is left half-written.
`Interrupted` is a KeyboardInterrupt, so no `except Exception` swallows it and code that
already handles Ctrl-C handles it; the CLI prints its one-line message and exits
128 + signal (130 for SIGINT, 143 for SIGTERM). `handling()` installs the handler for the
length of a call made from Python (a notebook's `train()`), where the CLI did not.
"""

from __future__ import annotations

import os
import signal
import sys
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)
GRACE_S = 5.0


class Interrupted(KeyboardInterrupt):
    """The process was asked to stop by `signum`; `message` says what was kept and how to go on."""

    def __init__(self, signum: int, message: str = "", where: str = ""):
        super().__init__(message)
        self.signum = signum
        self.message = message
        self.where = where  # where the work stopped, e.g. "at iteration 37 (303,104 world-steps)"

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class _State:
    signum: int | None = None  # the first signal received
    defer_depth = 0
    watchdog = None  # threading.Timer armed by an immediate stop, cancelled once it is handled
    label = "tirelay"  # who speaks in the watchdog's line


_state = _State()


def _handler(signum, frame) -> None:
    if _state.signum is not None:
        sys.stderr.write(f"\n{signal.Signals(signum).name} again: exiting now\n")
        sys.stderr.flush()
        os._exit(128 + signum)
    _state.signum = signum
    if _state.defer_depth == 0:
        _arm_watchdog(signum)
        raise Interrupted(signum)
    sys.stderr.write(f"\n{signal.Signals(signum).name}: stopping at the next safe point "
                     "(again to exit at once)\n")
    sys.stderr.flush()


def _arm_watchdog(signum: int) -> None:
    import threading

    def force_exit() -> None:
        sys.stderr.write(f"\n{_state.label}: interrupted; nothing was written\n")
        sys.stderr.flush()
        os._exit(128 + signum)

    _state.watchdog = threading.Timer(GRACE_S, force_exit)
    _state.watchdog.daemon = True
    _state.watchdog.start()


def _disarm_watchdog() -> None:
    if _state.watchdog is not None:
        _state.watchdog.cancel()
        _state.watchdog = None


def install() -> None:
    """Route SIGINT and SIGTERM through the handler above (main thread only)."""
    _state.signum = None
    for s in SIGNALS:
        signal.signal(s, _handler)


def set_label(label: str) -> None:
    """Who the watchdog's line names, e.g. 'tirelay render'."""
    _state.label = label


def installed() -> bool:
    return signal.getsignal(signal.SIGINT) is _handler


@contextmanager
def handling():
    """The handler (and a clear request state) for the body, unless this is not the main
    thread, where signals cannot be handled; the previous handlers come back after. A
    nested call inside a body that already handles changes nothing."""
    import threading

    if installed() or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    install()
    try:
        yield
    finally:
        _disarm_watchdog()  # the Interrupted got here: it was not swallowed
        for s, h in previous.items():
            signal.signal(s, h)


@contextmanager
def deferred():
    """Inside: a signal only sets `requested()`; the body stops at its next safe point."""
    _state.defer_depth += 1
    try:
        yield
    finally:
        _state.defer_depth -= 1


def requested() -> int | None:
    """The signal number of a pending stop request, or None."""
    return _state.signum


def raise_if_requested(message: str = "") -> None:
    if _state.signum is not None:
        raise Interrupted(_state.signum, message)
