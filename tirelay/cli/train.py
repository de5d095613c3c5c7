"""The learners' commands: `train`, `eval` and `bench train`."""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields

from tirelay.cli.options import (add_config_args, add_planner_args, check_checkpoint_path, check_override_names, count,
                                  finish_command, holding_run_folders, load_run_config, planner_line, policy_kwargs,
                                  positive_count, split_overrides, write_json)
from tirelay.cli.parser import add_help_all
from tirelay.config import field_docs
from tirelay.train.config import (ACTIVATIONS, ALGOS, ENCODERS, EPS_CORRECTIONS, FEATURES, LANE_SPLITS, LANES_IN,
                                  PRESETS, PRETRAINS, TANHS, TrainConfig)
from tirelay.types import ALL_POLICIES

TRAIN_EPILOG = """\
examples:
  tirelay train --algo mixgreedy --steps 2e6 --worlds 1024 --seeds 4 --out runs/mg
  tirelay train --algo mappo --steps 2e6 --seeds 4 --out runs/mappo --set n_nfz=[1,9]
  tirelay train --algo masac --steps 3e6 --seeds 3 --out runs/masac   # off-policy baseline (docs/baselines.md)
  tirelay train --out runs/mg --resume            # continue a stopped run from its last checkpoint
  tirelay eval --checkpoint runs/mg --replica all --episodes 1000 --set n_nfz=13

Every flag sets the TrainConfig field of the same name (underscores for dashes), and
--set KEY=VALUE sets any field of either config (--set lr=1e-3 is --lr 1e-3); a --config
TOML file may hold env fields (top level or [env]) and a [train] table, and flags
override it. The run folder's config.toml is the resolved config of both.

Ctrl-C (or SIGTERM) finishes the current iteration, writes checkpoint.pt, metrics.csv and
learning_curve.png and says how to continue (exit 130 / 143); a second Ctrl-C exits at
once. --resume on a folder stopped before its first checkpoint starts that run again from
the beginning, with its saved config.toml.

--help shows the flags most runs need; --help-all shows every TrainConfig field's flag
(PPO and off-policy internals, network and lane knobs), as does `tirelay config fields`.
"""

# The TrainConfig fields whose flags `train --help` shows; --help-all shows the rest.
EVERYDAY_FIELDS = {"algo", "steps", "worlds", "seeds", "seed", "rollout_steps", "lr", "encoder", "features", "pretrain",
                   "shield", "residual", "eps", "eps_decay", "eps_min", "checkpoint_every", "eval_every",
                   "tensorboard", "threads"}


def threads_arg(text: str) -> int:
    """--threads N, or auto (-1)."""
    return -1 if text.strip().lower() == "auto" else count(text)


_CHOICES = {"algo": ALGOS, "eps_correction": EPS_CORRECTIONS, "activation": ACTIVATIONS, "tanh": TANHS,
            "features": FEATURES, "encoder": ENCODERS, "pretrain": PRETRAINS, "lanes_in": LANES_IN,
            "lane_split": LANE_SPLITS}


def add_train_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig field; unset flags are absent from the namespace."""
    docs = field_docs(TrainConfig)
    default = TrainConfig()
    for f in fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        d = getattr(default, f.name)
        doc = docs.get(f.name, "")
        shown = {"eps_decay_every": "steps / eps_decays"}.get(f.name, d)
        # the default once: fields whose docstring already says it get no second one
        help_ = (doc if "default" in doc.lower() else f"{doc} (default: {shown})").replace("%", "%%")
        kw = dict(dest=f.name, default=argparse.SUPPRESS, help=help_)
        if f.type == "bool":
            p.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
        elif f.name == "threads":
            p.add_argument(flag, type=threads_arg, metavar="N|auto", **kw)
        elif f.type == "int":
            p.add_argument(flag, type=count, metavar="N", **kw)
        elif f.type in ("float", "float | None"):
            p.add_argument(flag, type=float, metavar="X", **kw)
        else:
            p.add_argument(flag, choices=_CHOICES.get(f.name), **kw)


def register(sub, bench_sub) -> None:
    names = {f.name for f in fields(TrainConfig)}

    p = sub.add_parser("train", help="train MAPPO, Mix-Greedy MAPPO, MASAC or MADDPG on the batched env",
                       description="Train S independent replicas of MAPPO / Mix-Greedy MAPPO, or of the off-policy "
                                   "baselines MASAC / MADDPG (CTDE: decentralised actors, centralised critics) "
                                   "in one process.",
                       epilog=TRAIN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, metavar="DIR", help="run folder (must be empty or absent unless --resume)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (only --steps, --checkpoint-every, "
                        "--eval-every, --eval-worlds, --tensorboard and the thread flags may change)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS),
                   help="a named recipe of train fields, below --config and explicit flags: 'strong' (MAPPO on rich "
                        "features, kickstarted from the heuristic; docs/strong-recipe.md), 'taught' (the same kickstarted "
                        "from the planner, with the orbit; docs/planner.md), 'invariant' (the set encoder: one "
                        "policy for any n_uavs and n_ground) (default: default)")
    add_config_args(p, "env fields at top level or under [env], and a [train] table")
    add_train_config_flags(p)
    add_help_all(p, names - EVERYDAY_FIELDS)
    p.set_defaults(func=lambda a: _cmd_train(a, names), heavy=True, check=lambda a: _check_train(a, names))

    p = sub.add_parser("eval", help="evaluate a checkpoint or a built-in policy on fresh worlds",
                       description="Run a trained policy (--checkpoint) or built-in ones (--policy) for the "
                                   "first episode of each of --episodes fresh worlds (seeds unused in training) "
                                   "and print mean ± 95% CI (normal over episodes; Student-t over replicas).")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--checkpoint", metavar="PATH", help="checkpoint.pt or a run folder")
    g.add_argument("--policy", nargs="+", choices=ALL_POLICIES,
                   help="built-in policies, run on the same worlds; with two or more, each is also compared "
                        "with the first world by world (paired)")
    p.add_argument("--episodes", type=positive_count, default=1000,
                   help="episodes (= fresh worlds) per policy (default 1000)")
    p.add_argument("--replica", default="0", help="which replica of the checkpoint: an index or 'all' (default 0)")
    p.add_argument("--stochastic", dest="deterministic", action="store_false", default=True,
                   help="sample each action from the policy's distribution; by default a checkpoint acts with "
                        "its means (deterministic), as the learning curve's evaluation does")
    p.add_argument("--deterministic", dest="deterministic", action="store_true", default=True,
                   help=argparse.SUPPRESS)  # the default now; kept so older scripts still run
    p.add_argument("--seed", type=count, default=None, help="eval worlds' seed (default 1000003)")
    add_planner_args(p)
    finish_command(p, _cmd_eval, config_what="RelayConfig; default: the checkpoint's env, or RelayConfig()",
                   check=_check_eval)

    b = bench_sub.add_parser("train", help="end-to-end training throughput (simulator vs learner)",
                             description="World-steps/s of full training iterations (rollout + update), with "
                                         "the time split between env.step, the rollout policy and the update.")
    b.add_argument("--algo", default="mappo", choices=ALGOS, help="the learner to measure (default mappo)")
    b.add_argument("--seeds", type=positive_count, nargs="+", default=[1, 2, 4],
                   help="replica counts to measure (default 1 2 4)")
    b.add_argument("--preset", default="default", choices=["benchmarl", *sorted(PRESETS)],
                   help="train fields to measure: a `tirelay train --preset` or 'benchmarl' (default: default)")
    b.add_argument("--iterations", type=positive_count, default=2,
                   help="at least this many timed iterations (default 2)")
    b.add_argument("--seconds", type=float, default=10.0, help="and at least this long (default 10 s)")
    b.add_argument("--worlds", type=positive_count, default=None,
                   help="worlds per replica (default: the preset's)")
    b.add_argument("--threads", type=threads_arg, default=1,
                   help="threads, or auto: 2 on an idle machine, else 1 (default 1; 0 = torch's default "
                        "intra-op threads). MAPPO / Mix-Greedy MAPPO with 2+ split the update over that many "
                        "lanes of one torch thread each (processes that also share the rollout's worlds and each "
                        "train their own actors and critics; --set lane_split=rows splits each minibatch's rows, "
                        "--set lanes_in=threads keeps the lanes in one process); MASAC / MADDPG use them as "
                        "torch intra-op threads")
    b.add_argument("--no-roofline", dest="roofline", action="store_false",
                   help="skip the FLOP count and the batched-GEMM roofline (a few seconds per measurement)")
    finish_command(b, _cmd_bench_train, check=lambda a: load_run_config(a, train_ok=True))


def _check_train(args, names: set[str]):
    """What `train` refuses before torch and Taichi load: a bad config, a run folder that is not
    empty (or has nothing to resume), a budget below one iteration. Returns (env config, TrainConfig)
    of a new run; None when resuming (the saved run's configs are read by the trainer)."""
    from pathlib import Path

    out = Path(args.out)
    explicit = {k: v for k, v in vars(args).items() if k in names}
    if args.resume:
        if not ((out / "checkpoint.pt").exists() or (out / "config.toml").exists()):
            raise FileNotFoundError(f"nothing to resume in {out}: no checkpoint.pt and no config.toml "
                                    "(start a new run without --resume)")
        env_sets, _ = split_overrides(args.overrides, train_ok=True)
        if args.config or env_sets:
            raise ValueError("--config/--set cannot change a resumed run's env; it continues with the env in "
                             f"{out / 'config.toml'}")
        return None
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} is a file; give a folder for the run")
    from tirelay import locks

    locks.refuse_if_held(out)  # another process's run: say whose, not just "not empty"
    others = sorted(p.name for p in out.iterdir() if p.name != locks.LOCK_NAME) if out.exists() else []
    if others:  # a lock file alone is what a run stopped before its first write leaves
        held = ", ".join(others[:5])
        raise ValueError(f"run folder {out} is not empty (holds {held}); pass --resume to continue that run, "
                         "or choose another --out")
    env_cfg, table = load_run_config(args, train_ok=True)  # [train] of --config, then --set train fields
    tc = TrainConfig.from_dict({**PRESETS[args.preset], **table, **explicit})
    if tc.steps < tc.iteration_steps:
        raise ValueError(f"--steps {tc.steps:,} is less than one iteration: worlds x rollout_steps = {tc.worlds} x "
                         f"{tc.rollout_steps} = {tc.iteration_steps:,} world-steps per replica; pass --steps "
                         f"{tc.iteration_steps} or more, or lower --worlds / --rollout-steps")
    return env_cfg, tc


def _cmd_train(args, names: set[str]) -> int:
    from tirelay.train.runner import train

    explicit = {k: v for k, v in vars(args).items() if k in names}
    if args.resume:
        env_sets, train_sets = split_overrides(args.overrides, train_ok=True)
        learner = train(args.out, resume=True, resume_changes={**train_sets, **explicit},
                        env_changes=bool(args.config or env_sets), progress=args.progress)
    else:
        env_cfg, tc = _check_train(args, names)
        if tc.steps % tc.iteration_steps:
            print(f"--steps {tc.steps:,} is not a whole number of iterations of {tc.iteration_steps:,} world-steps "
                  f"(worlds x rollout_steps): training {tc.iterations} iterations, "
                  f"{tc.iterations * tc.iteration_steps:,} world-steps per replica", file=sys.stderr)
        learner = train(args.out, env_cfg, tc, progress=args.progress)
    learner.close()  # its lane processes, if any
    print(f"trained {learner.tc.seeds} replica(s) for {learner.env_steps:,} world-steps each "
          f"({learner.iteration} iterations); results in {args.out}/ (metrics.csv, checkpoint.pt, learning_curve.png)")
    return 0


def _check_eval(args) -> None:
    """What `eval` refuses before torch and Taichi load: a missing checkpoint, unknown --set names,
    a bad config for the built-in policies."""
    if args.checkpoint:
        check_checkpoint_path(args.checkpoint)
        if args.config:
            load_run_config(args)  # the file exists and holds a valid config
        check_override_names(args.overrides)
    else:
        load_run_config(args)


def _cmd_eval(args) -> int:
    with holding_run_folders([args.json], "tirelay eval --json"):
        return _eval(args)


def _eval(args) -> int:
    from tirelay.policies import make_policy
    from tirelay.rollout import paired_gain
    from tirelay.tables import metrics_table
    from tirelay.train.evaluate import EVAL_SEED, across_replicas, evaluate

    seed = EVAL_SEED if args.seed is None else args.seed
    summaries: dict[str, dict] = {}
    payload: dict = {"episodes": args.episodes, "seed": seed,
                     "ci": "95%: normal 1.96*std/sqrt(n) over episodes; Student-t over replicas"}
    if args.checkpoint:
        from tirelay.train.checkpoint import TrainedPolicy, configs_of, load_checkpoint, replica_actor

        ckpt = load_checkpoint(args.checkpoint)
        train_env, tc = configs_of(ckpt)
        if seed in tc.seed_list:
            raise ValueError(f"--seed {seed} is one of the training seeds {tc.seed_list}: evaluate on fresh worlds")
        cfg, _ = load_run_config(args, base=train_env)
        replicas = range(tc.seeds) if args.replica == "all" else [_replica_index(args.replica)]
        for r in replicas:
            actor = replica_actor(ckpt, r)
            stats = evaluate(cfg, lambda s, a=actor: TrainedPolicy(a, train_env, args.deterministic, seed=s),
                             args.episodes, seed, progress=True)
            summaries[f"replica {r} (seed {tc.seed_list[r]})"] = stats.summary()
        payload.update(checkpoint=str(args.checkpoint), algo=tc.algo, deterministic=args.deterministic,
                       train_config=tc.to_dict())
        if len(summaries) > 1:
            payload["across_replicas"] = across_replicas(summaries)
    else:
        cfg, _ = load_run_config(args)
        made: dict = {}
        made_planners: list = []  # one per evaluation batch

        def make(s, name):
            made[name] = make_policy(name, cfg, seed=s, **policy_kwargs(args, name))
            if name == "planner":
                made_planners.append(made[name])
            return made[name]

        stats = {name: evaluate(cfg, lambda s, n=name: make(s, n), args.episodes, seed, progress=True)
                 for name in args.policy}
        summaries = {name: st.summary() for name, st in stats.items()}
        if "planner" in made:
            payload["planner"] = {**vars(made["planner"].settings), "cost": made["planner"].settings.cost,
                                  "simulated_world_steps": sum(pl.simulated_steps for pl in made_planners)}
        first = args.policy[0]
        payload["paired"] = {f"{name} - {first}": paired_gain(stats[first], stats[name], "return")
                             for name in args.policy[1:]}
    shown = dict(summaries)
    if "across_replicas" in payload:
        shown[f"mean of {len(summaries)} seeds (t-CI)"] = payload["across_replicas"]
    acting = ""
    if args.checkpoint:
        acting = ("; deterministic actions (the policy's means; --stochastic samples)" if args.deterministic
                  else "; sampled actions (--stochastic)")
    print(f"{args.episodes} episodes each on fresh worlds (seed {seed}){acting}; mean ± 95% CI half-width")
    print(metrics_table(shown, cfg))
    for pair, g in payload.get("paired", {}).items():
        print(f"return, {pair} on the same worlds: {g['diff']:+.1f} ± {g['ci95']:.1f} ({g['pct']:+.2f}% ± "
              f"{g['pct_ci95']:.2f}%, {g['n']} pairs, p = {g['p']:.2g})")
    if "planner" in payload:
        print(planner_line(payload["planner"]))
    payload.update(config=cfg.to_dict(), metrics=summaries)
    write_json(args.json, payload)
    return 0


def _replica_index(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"--replica must be an index or 'all', got {text!r}") from None


def _cmd_bench_train(args) -> int:
    from tirelay.train.bench import bench_train, format_bench

    cfg, train_sets = load_run_config(args, train_ok=True)  # --set also takes train fields: rollout_steps=64
    results = []
    for s in args.seeds:
        extra = {"threads": args.threads, **({} if args.worlds is None else {"worlds": args.worlds}), **train_sets}
        r = bench_train(cfg, args.algo, s, args.preset, args.iterations, args.seconds, extra=extra,
                        roofline=args.roofline)
        results.append(r)
        print(f"seeds={s}: {r['world_steps_per_s']:,.0f} world-steps/s", flush=True)
    print(format_bench(results))
    write_json(args.json, {"results": results, "config": cfg.to_dict()})
    return 0
