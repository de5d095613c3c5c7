"""The `tirelay` command line. Run `tirelay --help`, or `tirelay COMMAND --help`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tirelay.config import RelayConfig

EPILOG = """\
examples:
  tirelay rollout --policy heuristic --worlds 1024 --steps 200
  tirelay rollout --policy random --set n_nfz=[1,13] --set nfz_mode=destroy --json out.json
  tirelay calibrate
  tirelay bench env --worlds 1 64 4096

Every command that prints results also takes --json PATH and writes the same numbers there.
Configs: --config FILE.toml (fields at top level or under [env]), then --set key=value
(repeatable; values in TOML syntax, e.g. --set n_nfz=[1,5] --set nfz_mode=block).
"""


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="start from this RelayConfig TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config field (repeatable), e.g. --set n_uavs=5")


def _add_json_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")


def load_config(args: argparse.Namespace) -> RelayConfig:
    cfg = RelayConfig.from_toml(args.config) if args.config else RelayConfig()
    return cfg.with_overrides(args.overrides)


def _write_json(path: str | None, payload: dict) -> None:
    if path:
        from tirelay.io import atomic_write_json

        atomic_write_json(Path(path), payload)
        print(f"wrote {path}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tirelay", description="Massively parallel multi-UAV air-ground relay simulator and learners.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("rollout", help="run a built-in policy on many worlds and print episode metrics",
                       description="Run a built-in policy (random, hover, heuristic) on a batch of worlds "
                                   "and print the metrics of the episodes that finished.")
    p.add_argument("--policy", default="heuristic", choices=["random", "hover", "heuristic"])
    p.add_argument("--worlds", type=int, default=1024, help="worlds stepped together (default 1024)")
    p.add_argument("--steps", type=int, default=200, help="steps to run; with max_steps=200, 200 steps = one episode per world")
    p.add_argument("--seed", type=int, default=0)
    _add_config_args(p)
    _add_json_arg(p)
    p.set_defaults(func=_cmd_rollout)

    p = sub.add_parser("calibrate", help="link probability vs distance, and the built-in policies' returns",
                       description="Evidence that the task is not degenerate: the link-probability curve "
                                   "against distance for several powers, and the returns of random, hover "
                                   "and heuristic on the config.")
    p.add_argument("--worlds", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    _add_config_args(p)
    _add_json_arg(p)
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("bench", help="benchmarks (env)", description="Throughput benchmarks.")
    bsub = p.add_subparsers(dest="target", metavar="TARGET")
    b = bsub.add_parser("env", help="world-steps/s of the Taichi env against the NumPy reference",
                        description="World-steps per second of the full step (dynamics, links, reward, "
                                    "observations, state, autoreset) for several batch sizes, Taichi "
                                    "against the NumPy reference, on fixed random actions.")
    b.add_argument("--worlds", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384, 65536])
    b.add_argument("--seconds", type=float, default=2.0, help="time spent per measurement (default 2)")
    b.add_argument("--reference-max-worlds", type=int, default=1024,
                   help="skip the (slow) NumPy reference above this many worlds")
    _add_config_args(b)
    _add_json_arg(b)
    b.set_defaults(func=_cmd_bench_env)
    parser._bench_parser = p
    _register_extensions(sub, bsub)
    return parser


# Modules that add commands: each has register(sub, bench_sub) adding parsers with
# set_defaults(func=...), where func(args) -> exit code.
EXTENSIONS = ("tirelay.render_cli", "tirelay.train.cli", "tirelay.train.sweep_cli")


def _register_extensions(sub, bench_sub) -> None:
    import importlib

    for name in EXTENSIONS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue  # not built yet
            raise
        mod.register(sub, bench_sub)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        if args.command == "bench":
            parser._bench_parser.print_help()
        else:
            parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as e:
        print(f"tirelay {args.command}: error: {e}", file=sys.stderr)
        return 2


def _cmd_rollout(args):
    from tirelay.commands import cmd_rollout

    return cmd_rollout(args, load_config(args))


def _cmd_calibrate(args):
    from tirelay.commands import cmd_calibrate

    return cmd_calibrate(args, load_config(args))


def _cmd_bench_env(args):
    from tirelay.bench import cmd_bench_env

    return cmd_bench_env(args, load_config(args))


if __name__ == "__main__":
    sys.exit(main())
