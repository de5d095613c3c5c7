"""The world's commands: `rollout`, `calibrate`, `bench env` and `config`."""

from __future__ import annotations

import argparse

from tirelay.cli.options import add_config_args, count, finish_command, load_config, positive_count
from tirelay.types import POLICIES

DEFAULT_BENCH_WORLDS = [1, 64, 1024, 4096, 16384, 65536]

CONFIG_EPILOG = """\
examples:
  tirelay config fields                 # every RelayConfig and TrainConfig field, its default and meaning
  tirelay config fields nfz             # only the fields whose name contains 'nfz'
  tirelay config show --set n_uavs=5    # the resolved config as TOML (a file for --config)
"""


def register(sub, bench_sub) -> None:
    p = sub.add_parser("rollout", help="run a built-in policy on many worlds and print episode metrics",
                       description="Run a built-in policy (random, hover, heuristic) on a batch of worlds "
                                   "and print the metrics of the episodes that finished.")
    p.add_argument("--policy", default="heuristic", choices=POLICIES, help="the policy (default heuristic)")
    p.add_argument("--worlds", type=positive_count, default=1024, help="worlds stepped together (default 1024)")
    p.add_argument("--steps", type=positive_count, default=200,
                   help="steps to run (default 200; with max_steps=200, one episode per world)")
    finish_command(p, _cmd_rollout, seed="seed of the worlds and of the policy")

    p = sub.add_parser("calibrate", help="link probability vs distance, and the built-in policies' returns",
                       description="Evidence that the task is not degenerate: the link-probability curve "
                                   "against distance for several powers, and the returns of random, hover "
                                   "and heuristic on the config.")
    p.add_argument("--worlds", type=positive_count, default=1024,
                   help="worlds (one episode each) per built-in policy (default 1024)")
    finish_command(p, _cmd_calibrate, seed="seed of the worlds and of the policies")

    b = bench_sub.add_parser("env", help="world-steps/s of the Taichi env against the NumPy reference",
                             description="World-steps per second of the full step (dynamics, links, reward, "
                                         "observations, state, autoreset) for several batch sizes, Taichi "
                                         "against the NumPy reference, on fixed random actions.")
    b.add_argument("--worlds", type=positive_count, nargs="+", default=DEFAULT_BENCH_WORLDS,
                   help="batch sizes to measure (default 1 64 1024 4096 16384 65536)")
    b.add_argument("--seconds", type=float, default=2.0, help="time spent per measurement (default 2)")
    b.add_argument("--reference-max-worlds", type=count, default=1024,
                   help="skip the (slow) NumPy reference above this many worlds (default 1024)")
    b.add_argument("--profile", action="store_true",
                   help="instead, the step's cost by phase (move, GP motion, links, connectivity, explore, "
                        "observations, autoreset) at each --worlds (default then 1 4096 65536)")
    finish_command(b, _cmd_bench_env)

    p = sub.add_parser("config", help="list the config fields, or print a resolved config as TOML",
                       description="The fields of RelayConfig (the world: --set, [env]) and TrainConfig "
                                   "(the learners: train flags, [train]), with defaults and meanings.",
                       epilog=CONFIG_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    csub = p.add_subparsers(dest="action", metavar="ACTION")
    c = csub.add_parser("fields", help="every field, its default and what it means",
                        description="Every RelayConfig and TrainConfig field, its default and what it means.")
    c.add_argument("match", nargs="?", help="only fields whose name contains this text")
    c.set_defaults(func=_cmd_config_fields)
    c = csub.add_parser("show", help="the resolved config (--config, --set) as TOML",
                        description="The RelayConfig that --config and --set give, as TOML.")
    add_config_args(c)
    c.set_defaults(func=_cmd_config_show)
    p.set_defaults(subparser=p)


def _cmd_rollout(args):
    from tirelay.commands import cmd_rollout

    return cmd_rollout(args, load_config(args))


def _cmd_calibrate(args):
    from tirelay.commands import cmd_calibrate

    return cmd_calibrate(args, load_config(args))


def _cmd_bench_env(args):
    from tirelay.bench import cmd_bench_env, cmd_bench_profile

    if args.profile:
        if args.worlds == DEFAULT_BENCH_WORLDS:
            args.worlds = [1, 4096, 65536]
        return cmd_bench_profile(args, load_config(args))
    return cmd_bench_env(args, load_config(args))


def _cmd_config_fields(args) -> int:
    from tirelay.config import RelayConfig, config_field_rows
    from tirelay.train.config import TrainConfig

    shown = 0
    for cls, where in ((RelayConfig, "--set KEY=VALUE, or [env] in a --config file"),
                       (TrainConfig, "tirelay train --key-name VALUE, or [train] in a --config file")):
        rows = [r for r in config_field_rows(cls) if not args.match or args.match in r[0]]
        if rows:
            w0, w1 = (max(len(r[i]) for r in rows) for i in (0, 1))
            print(f"{cls.__name__} ({where}):")
            for name, default, meaning in rows:
                print(f"  {name:<{w0}}  {default:<{w1}}  {meaning}")
            print()
            shown += len(rows)
    if not shown:
        raise ValueError(f"no config field name contains {args.match!r}")
    return 0


def _cmd_config_show(args) -> int:
    import tomli_w

    print(tomli_w.dumps({"env": load_config(args).to_dict()}), end="")
    return 0
