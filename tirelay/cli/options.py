"""Options every command group shares, defined once: counts, --config/--set, --json, --seed.

Nothing here imports torch or Taichi: building the parser (and so `--help`) stays instant.
"""

from __future__ import annotations

import argparse
import re
from decimal import Decimal
from pathlib import Path

# Counts: a decimal number, with underscores between digits and a power of ten, whose value
# is whole (1000, 1_000, 1e3, 1.5e5); read exactly, never through a float.
_COUNT = re.compile(r"[+-]?\d(?:_?\d)*(?:\.\d(?:_?\d)*)?(?:[eE][+-]?\d+)?")
MAX_COUNT_DIGITS = 30  # a bound on 10**exponent, so a typo such as 1e999999999 is refused, not computed


def count(text: str) -> int:
    """An integer flag value in any notation whose value is whole: 1000, 1_000, 1e3, 1.5e5, 2.5e2;
    one that is not (2.55e1 = 25.5) is refused, so a typo never silently rounds."""
    t = text.strip()
    example = "such as 200, 2e2, 1.5e5 or 2_000"
    if not _COUNT.fullmatch(t):
        raise argparse.ArgumentTypeError(f"expected a whole number {example}, got {text!r}")
    value = Decimal(t.replace("_", ""))
    if value.adjusted() >= MAX_COUNT_DIGITS:
        raise argparse.ArgumentTypeError(f"expected a whole number below 1e{MAX_COUNT_DIGITS}, got {text!r}")
    if value != value.to_integral_value():
        raise argparse.ArgumentTypeError(f"expected a whole number {example}, got {text!r} (= {value.normalize():f}, "
                                         "not whole)")
    return int(value)


def positive_count(text: str) -> int:
    n = count(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return n


ENV_FILE = "RelayConfig fields, at top level or under [env]"  # what a --config file holds by default


def add_config_args(p: argparse.ArgumentParser, what: str = ENV_FILE) -> None:
    p.add_argument("--config", metavar="FILE.toml", help=f"start from this TOML file ({what})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config field (repeatable; TOML values), e.g. --set n_uavs=5 "
                        "--set n_nfz=[1,5]; `tirelay train` also takes TrainConfig fields (--set lr=1e-3); "
                        "`tirelay config fields` lists them")


def add_json_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH (atomically)")


def add_seed_arg(p: argparse.ArgumentParser, what: str, default: int | None = 0) -> None:
    shown = "" if default is None else f" (default {default})"
    p.add_argument("--seed", type=count, default=default, help=f"{what}{shown}")


def split_overrides(assignments: list[str], train_ok: bool = False) -> tuple[list[str], dict]:
    """--set KEY=VALUE strings -> (RelayConfig assignments, {TrainConfig field: value}). One
    flag for both configs: `tirelay train --set lr=1e-3` is `--lr 1e-3`; elsewhere a
    TrainConfig field is refused with the reason."""
    from dataclasses import fields

    from tirelay.config import RelayConfig, parse_value
    from tirelay.train.config import TrainConfig

    env_names = {f.name for f in fields(RelayConfig)}
    train_names = {f.name for f in fields(TrainConfig)}
    env, train = [], {}
    for a in assignments:
        key, sep, raw = a.partition("=")
        key = key.strip()
        if sep and key in train_names and key not in env_names:
            if not train_ok:
                raise ValueError(f"{key} is a TrainConfig field: it sets how `tirelay train` learns, not the world "
                                 "this command runs")
            train[key] = parse_value(raw.strip())
        else:
            env.append(a)
    return env, train


def finish_command(p: argparse.ArgumentParser, func, seed: str | None = None, json: bool = True,
                   config_what: str = ENV_FILE, check=None) -> None:
    """The options a command that runs worlds ends with: --seed (`seed` says what it seeds),
    --config/--set, --json; then its function (it loads torch and Taichi) and `check`, what
    can be refused before they load (default: the config of --config and --set)."""
    if seed:
        add_seed_arg(p, seed)
    add_config_args(p, config_what)
    if json:
        add_json_arg(p)
    p.set_defaults(func=func, heavy=True, check=check or load_config)


def check_override_names(assignments: list[str], train_ok: bool = False) -> None:
    """Refuse --set names that are no config field (closest names given), before any config is
    built: for commands whose base config comes from a checkpoint."""
    from dataclasses import fields

    from tirelay.config import RelayConfig, unknown_fields_error

    env, _ = split_overrides(assignments, train_ok)
    known = [f.name for f in fields(RelayConfig)]
    for a in env:
        if "=" not in a:
            raise ValueError(f"--set expects key=value, got {a!r}")
    unknown = {a.partition("=")[0].strip() for a in env} - set(known)
    if unknown:
        raise unknown_fields_error("RelayConfig", unknown, known)


def check_checkpoint_path(path: str) -> None:
    """A checkpoint file, or a run folder holding checkpoint.pt, must exist (checked before torch loads)."""
    p = Path(path)
    if p.is_dir():
        p = p / "checkpoint.pt"
    if not p.exists():
        raise FileNotFoundError(f"checkpoint not found: {p}")  # the message of train.checkpoint's own check


def load_config(args: argparse.Namespace):
    """The RelayConfig of --config and --set."""
    from tirelay.config import RelayConfig

    cfg = RelayConfig.from_toml(args.config) if args.config else RelayConfig()
    return cfg.with_overrides(split_overrides(args.overrides)[0])


def load_run_config(args: argparse.Namespace, base=None, train_ok: bool = False):
    """(RelayConfig, train fields) of --config (which may hold both: [env], [train]) and --set
    (RelayConfig fields, and TrainConfig ones where `train_ok`), over `base`."""
    from tirelay.config import RelayConfig
    from tirelay.train.config import read_run_config

    cfg = base if base is not None else RelayConfig()
    table: dict = {}
    if args.config:
        cfg, table = read_run_config(args.config)
    env, train = split_overrides(args.overrides, train_ok)
    return cfg.with_overrides(env), {**table, **train}


def add_planner_args(p: argparse.ArgumentParser) -> None:
    """The planner's knobs (tirelay.planner.PlannerSettings), for `--policy planner`."""
    g = p.add_argument_group("the planner (--policy planner: model-predictive control on branched worlds; "
                             "cost = iterations x candidates x futures x horizon simulated world-steps per "
                             "world and step)")
    g.add_argument("--plan-candidates", type=count, default=64, metavar="K",
                   help="candidate plans per world and iteration, >= 2 (default 64)")
    g.add_argument("--plan-horizon", type=count, default=20, metavar="H", help="steps simulated ahead (default 20)")
    g.add_argument("--plan-iterations", type=count, default=1, metavar="I",
                   help="cross-entropy iterations per step (default 1; the search is also carried to the next step)")
    g.add_argument("--plan-futures", type=count, default=1, metavar="F",
                   help="simulated futures each plan is scored on (default 1)")
    g.add_argument("--plan-elite", type=float, default=0.125, metavar="FRAC",
                   help="fraction of candidates the search refits to (default 0.125)")


def planner_knobs(args: argparse.Namespace) -> dict:
    """PlannerSettings fields from the --plan-* flags."""
    return {"candidates": args.plan_candidates, "horizon": args.plan_horizon, "iterations": args.plan_iterations,
            "futures": args.plan_futures, "elite": args.plan_elite}


def policy_kwargs(args: argparse.Namespace, name: str) -> dict:
    """make_policy's keyword arguments for the built-in policy `name`."""
    return planner_knobs(args) if name == "planner" else {}


def planner_line(s: dict) -> str:
    """What the planner cost, in one line (`s`: its settings, cost and simulated world-steps)."""
    line = (f"planner: K={s['candidates']} candidates x H={s['horizon']} steps x {s['iterations']} iteration(s) x "
            f"{s['futures']} future(s) = {s['cost']:,} simulated world-steps per world per step")
    return line + (f"; {s['simulated_world_steps']:,} in all" if "simulated_world_steps" in s else "")


def holding_run_folders(paths, doing: str):
    """Hold (tirelay.locks) every run folder that one of the output `paths` (None: no output) is
    written into, for the body: a folder where `tirelay train` runs refuses a second writer."""
    from contextlib import ExitStack

    from tirelay import locks

    stack = ExitStack()
    for folder in sorted({Path(p).parent for p in paths if p}):
        if locks.lock_path(folder).exists():  # a run folder: train leaves its lock file there
            stack.enter_context(locks.hold(folder, doing))
    return stack


def write_json(path: str | None, payload: dict) -> None:
    """Write `payload` to --json PATH (if given) atomically, and say so; a run folder it goes into
    is held while it is written (`holding_run_folders`)."""
    if path:
        import json

        from tirelay.io import atomic_write_json

        with holding_run_folders([path], "a --json write"):
            atomic_write_json(Path(path), json.loads(json.dumps(payload, default=float)))
        print(f"wrote {path}")
