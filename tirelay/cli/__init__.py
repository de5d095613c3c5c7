"""The `tirelay` command line. Run `tirelay --help`, or `tirelay COMMAND --help`.

One module per command group, each with `register(sub, bench_sub)`:
    world   rollout, calibrate, bench env, config
    render  render, bench render
    train   train, eval, bench train
    sweep   sweep, sweep-run, report
Building the parser imports no torch and no Taichi (help is instant); a command imports
what it needs when it runs, after its `check` (set_defaults) has refused what it can without
them: a bad config, run folder or checkpoint path fails in well under a second. `main` turns
the errors users can fix into one line (exit 2; a misspelt flag gets the closest ones,
tirelay.cli.parser), a write that failed (a full disk: tirelay.io.WriteFailed) and a learner
that diverged into one line (exit 1), and Ctrl-C / SIGTERM into one line (exit 130 / 143;
tirelay.interrupts).
"""

from __future__ import annotations

import argparse
import sys

from tirelay.cli import render, sweep, train, world
from tirelay.cli.parser import ForgivingParser
from tirelay.io import WriteFailed
from tirelay.train.divergence import Diverged

EPILOG = """\
examples:
  tirelay train --steps 1e6 --out runs/quick     # Mix-Greedy MAPPO; video: tirelay render --checkpoint runs/quick
  tirelay rollout --policy heuristic --worlds 1024 --steps 200
  tirelay rollout --policy random --set n_nfz=[1,13] --set nfz_mode=destroy --json out.json
  tirelay calibrate
  tirelay bench env --worlds 1 64 4096
  tirelay config fields                          # every config field, its default and meaning

Every command that prints results also takes --json PATH and writes the same numbers there.
Configs: --config FILE.toml (fields at top level or under [env]), then --set key=value
(repeatable; values in TOML syntax, e.g. --set n_nfz=[1,5] --set nfz_mode=block).
Counts take any notation of a whole number: 1000, 1_000, 1e3, 1.5e5. Ctrl-C stops cleanly: `train`
keeps a checkpoint to --resume; a full disk or a diverging learner stops it with one line.
"""

GROUPS = (world, render, train, sweep)

# Exceptions whose message is the whole story (bad input, missing files, a folder another
# process holds): one line, exit 2.
USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError)
# Work that stopped on its way, with what was kept and how to go on: one line, exit 1.
STOPS = (WriteFailed, Diverged)


def build_parser() -> argparse.ArgumentParser:
    parser = ForgivingParser(
        prog="tirelay", description="Massively parallel multi-UAV air-ground relay simulator and learners.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    b = sub.add_parser("bench", help="throughput benchmarks (env, train, render)",
                       description="Throughput benchmarks: the env step, end-to-end training, the renderer.")
    bench_sub = b.add_subparsers(dest="target", metavar="TARGET")
    b.set_defaults(subparser=b)
    for group in GROUPS:
        group.register(sub, bench_sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from tirelay import interrupts

    with interrupts.handling():  # from the start: a Ctrl-C during start-up is one line too
        args = None
        try:
            args = build_parser().parse_args(argv)
            interrupts.set_label(f"tirelay {_name(args)}")  # the watchdog's line names the command
            return _run(args)
        except interrupts.Interrupted as e:
            print(f"\ntirelay {_name(args)}: {e.message or 'interrupted; nothing was written'}", file=sys.stderr)
            return e.exit_code
        except Exception:
            signum = interrupts.requested()
            if signum is None:
                raise
            # raised by the interruption itself (e.g. a C extension's import turns it into
            # "ImportError: initialization failed"): the stop, not a bug
            print(f"\ntirelay {_name(args)}: interrupted; nothing was written", file=sys.stderr)
            return 128 + signum


def _run(args: argparse.Namespace) -> int:
    if getattr(args, "func", None) is None:  # a command group without its subcommand
        (getattr(args, "subparser", None) or build_parser()).print_help()
        return 2
    name = _name(args)
    try:
        if getattr(args, "check", None) is not None:  # what can be refused before torch and Taichi load
            args.check(args)
        if getattr(args, "heavy", False):
            print(f"tirelay {name}: loading torch and Taichi, compiling kernels (cached after the first run)...",
                  file=sys.stderr, flush=True)
            _load_heavy_modules()
        return int(args.func(args) or 0)
    except STOPS as e:
        print(f"tirelay {name}: error: {_one_line(e)}", file=sys.stderr)
        return 1
    except USER_ERRORS as e:
        print(f"tirelay {name}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `tirelay ... | head`: the reader left; say nothing more
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def _load_heavy_modules() -> None:
    """Import the C extensions every heavy command needs with signals deferred: a Ctrl-C
    inside a C extension's initialisation would surface as an ImportError."""
    from tirelay import interrupts

    with interrupts.deferred():
        import cv2  # noqa: F401
        import torch  # noqa: F401

        import tirelay.kernels.runtime  # noqa: F401  (Taichi, imported quietly)
    interrupts.raise_if_requested()


def _name(args: argparse.Namespace | None) -> str:
    """'train', 'bench env', 'config fields': the command as typed."""
    if args is None:
        return ""
    parts = (getattr(args, "command", None), getattr(args, "target", None) or getattr(args, "action", None))
    return " ".join(x for x in parts if x)


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    if isinstance(e, OSError) and e.filename and str(e.filename) not in text:
        text += f": {e.filename}"
    return text


__all__ = ["build_parser", "main"]
