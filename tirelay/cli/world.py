"""The world's commands: `rollout`, `calibrate`, `bench env` and `config`."""

from __future__ import annotations

import argparse

from tirelay.cli.options import (add_config_args, add_planner_args, count, finish_command, load_config,
                                 planner_line, policy_kwargs, positive_count, write_json)
from tirelay.types import ALL_POLICIES, POLICIES

DEFAULT_BENCH_WORLDS = [1, 64, 1024, 4096, 16384, 65536]

CONFIG_EPILOG = """\
examples:
  tirelay config fields                 # every RelayConfig and TrainConfig field, its default and meaning
  tirelay config fields nfz             # only the fields whose name contains 'nfz'
  tirelay config show --set n_uavs=5    # the resolved config as TOML (a file for --config)
"""


def register(sub, bench_sub) -> None:
    p = sub.add_parser("rollout", help="run a built-in policy on many worlds and print episode metrics",
                       description="Run a built-in policy (random, hover, heuristic, planner) on a batch of "
                                   "worlds and print the metrics of the episodes that finished.")
    p.add_argument("--policy", default="heuristic", choices=ALL_POLICIES, help="the policy (default heuristic)")
    p.add_argument("--worlds", type=positive_count, default=1024, help="worlds stepped together (default 1024)")
    p.add_argument("--steps", type=positive_count, default=200,
                   help="steps to run (default 200; with max_steps=200, one episode per world)")
    add_planner_args(p)
    finish_command(p, _cmd_rollout, seed="seed of the worlds and of the policy")

    p = sub.add_parser("calibrate", help="link probability vs distance, and the built-in policies' returns",
                       description="Evidence that the task is not degenerate: the link-probability curve "
                                   "against distance for several powers, and the returns of random, hover "
                                   "and heuristic on the config. With --set channel=a2g also the LoS "
                                   "probability against elevation for every environment preset and the "
                                   "link probability against altitude. With --set interference=cochannel "
                                   "also random, hover at several powers and the heuristic (aware of "
                                   "interference and blind to it) at n_channels 1 and N, for sinr_th_db "
                                   "around the config's.",
                       epilog="examples:\n  tirelay calibrate\n"
                              "  tirelay calibrate --set channel=a2g --set environment=urban\n"
                              "  tirelay calibrate --set interference=cochannel --worlds 256\n"
                              "  tirelay calibrate --set channel=a2g --set altitude_mode=action --worlds 256",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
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


def _cmd_rollout(args) -> int:
    from tirelay.env import RelayEnv
    from tirelay.policies import make_policy
    from tirelay.rollout import run_policy
    from tirelay.tables import metrics_table

    config = load_config(args)
    policy = make_policy(args.policy, config, seed=args.seed, **policy_kwargs(args, args.policy))
    stats = run_policy(RelayEnv(config, args.worlds, seed=args.seed), policy, args.steps, progress=True)
    if stats.episodes == 0:
        print(f"no episode finished within {args.steps} steps (max_steps={config.max_steps}); run longer")
        return 1
    summary = stats.summary()
    print(f"policy {args.policy}: {stats.episodes} episodes over {args.worlds} worlds (mean ± 95% CI half-width)")
    print(metrics_table({args.policy: summary}, config))
    payload = {"policy": args.policy, "worlds": args.worlds, "steps": args.steps, "seed": args.seed,
               "config": config.to_dict(), "metrics": summary}
    if args.policy == "planner":
        payload["planner"] = {**vars(policy.settings), "cost": policy.settings.cost,
                              "simulated_world_steps": policy.simulated_steps}
        print(planner_line(payload["planner"]))
    write_json(args.json, payload)
    return 0


def _cmd_calibrate(args) -> int:
    from tirelay.calibration import (ALTITUDE_POWER_DBM, ALTITUDES_M, DISTANCES_M, ELEVATIONS_DEG, POWERS_DBM,
                                     evaluate_policy, link_curve, los_curve)
    from tirelay.tables import format_table, metrics_table

    config = load_config(args)
    powers, dists = list(POWERS_DBM), list(DISTANCES_M)
    curves = link_curve(config, powers, dists)
    a2g = config.channel == "a2g"
    draws = f"LoS/NLoS, shadowing and fading, {config.environment}" if a2g else "shadowing and Rayleigh fading"
    alone = ", no co-channel interferer (SINR over the noise floor)" if config.cochannel else ""
    print(f"mean air-ground link probability (over {draws}) by transmit power and horizontal distance, "
          f"at {config.uav_altitude_m:g} m{alone}")
    print(format_table(["power \\ dist"] + [f"{d} m" for d in dists],
                       [[f"{p} dBm"] + [f"{v:.2f}" for v in row] for p, row in zip(powers, curves)]))
    print()
    channel = {}
    if a2g:
        elevations, altitudes = list(ELEVATIONS_DEG), list(ALTITUDES_M)
        los = los_curve(config, elevations)
        print("line-of-sight probability P_LoS by elevation angle, each environment preset (docs/model.md §13)")
        print(format_table(["environment \\ elevation"] + [f"{e} deg" for e in elevations],
                           [[name + (" (this config)" if name == config.environment else "")]
                            + [f"{v:.2f}" for v in row] for name, row in los.items()]))
        print()
        by_alt = [link_curve(config, [ALTITUDE_POWER_DBM], dists, altitude_m=h)[0] for h in altitudes]
        print(f"the altitude trade-off: mean link probability at {ALTITUDE_POWER_DBM} dBm by UAV altitude and "
              f"horizontal distance ({config.environment})")
        print(format_table(["altitude \\ dist"] + [f"{d} m" for d in dists],
                           [[f"{h} m"] + [f"{v:.2f}" for v in row] for h, row in zip(altitudes, by_alt)]))
        print()
        channel = {"elevations_deg": elevations, "p_los": los, "altitudes_m": altitudes,
                   "power_dbm": ALTITUDE_POWER_DBM, "by_altitude": by_alt}
    summaries = {}
    for name in POLICIES:
        summaries[name] = evaluate_policy(config, name, args.worlds, config.max_steps, args.seed).summary()
    print(f"built-in policies, one episode in each of {args.worlds} worlds (mean ± 95% CI half-width)")
    print(metrics_table(summaries, config))
    ret = {n: summaries[n]["return"] for n in summaries}
    best_floor = max(ret["random"]["mean"], ret["hover"]["mean"])
    lead = ret["heuristic"]["mean"] - best_floor
    ok = lead > 3 * (ret["heuristic"]["ci95"] + max(ret["random"]["ci95"], ret["hover"]["ci95"]))
    print()
    print(f"heuristic leads the better of random/hover by {lead:.1f} return ({100 * lead / abs(best_floor):.0f}%): "
          f"{'not degenerate' if ok else 'WARNING: heuristic does not clearly win'}")
    extra = {"interference": _print_interference_grid(config, args)} if config.cochannel else {}
    write_json(args.json, {"config": config.to_dict(), "link_probability": {
        "powers_dbm": powers, "distances_m": dists, "air_ground": curves, **channel},
        "policies": summaries, "heuristic_lead": lead, "heuristic_clearly_wins": bool(ok), **extra})
    return 0 if ok else 1


def _print_interference_grid(config, args) -> list[dict]:
    """The §14 calibration (docs/model-notes.md): one table per n_channels, a row per policy, a
    column per sinr_th_db; each cell the return and coverage / relay connectivity."""
    from tirelay.calibration import INTERFERENCE_POLICIES, interference_grid
    from tirelay.tables import format_table

    print()
    rows = interference_grid(config, args.worlds, args.seed,
                             progress=lambda r: print(f"  n_channels {r['n_channels']}, sinr_th {r['sinr_th_db']:g} dB, "
                                                      f"{r['policy']}: return {r['return']:.1f}", flush=True))
    ths = sorted({r["sinr_th_db"] for r in rows})
    for n_channels in sorted({r["n_channels"] for r in rows}):
        at = {(r["policy"], r["sinr_th_db"]): r for r in rows if r["n_channels"] == n_channels}
        shared = "every UAV on one channel" if n_channels == 1 else "a channel per UAV"
        print(f"\nco-channel interference, n_channels = {n_channels} ({shared}): return, coverage / relay "
              f"connectivity by sinr_th_db; one episode in each of {args.worlds} worlds")
        header = ["policy \\ sinr_th"] + [f"{t:g} dB" + (" (config)" if t == config.sinr_th_db else "") for t in ths]
        table = [[label] + [f"{at[label, t]['return']:.1f}  {at[label, t]['coverage']:.2f} / "
                            f"{at[label, t]['connectivity']:.2f}" for t in ths] for label, _, _ in INTERFERENCE_POLICIES]
        table.append(["links interference-limited, heuristic"]
                     + [f"{at['heuristic', t]['interference_limited']:.2f}" for t in ths])
        print(format_table(header, table))
    return rows


def _cmd_bench_env(args) -> int:
    if args.profile:
        return _cmd_bench_profile(args)
    from tirelay.bench import fixed_actions, machine_description, measure
    from tirelay.env import RelayEnv
    from tirelay.reference import ReferenceEnv
    from tirelay.tables import format_table

    config = load_config(args)
    machine = machine_description()
    rows, results = [], []
    for W in args.worlds:
        actions = fixed_actions(config, W)
        fast_sps, steps = measure(RelayEnv(config, W, seed=0), actions, args.seconds)
        ref_sps = None
        if W <= args.reference_max_worlds:
            ref_sps, _ = measure(ReferenceEnv(config, W, seed=0), actions, min(args.seconds, 2.0), min_steps=1)
        results.append({"worlds": W, "taichi_world_steps_per_s": fast_sps, "taichi_steps_per_s": fast_sps / W,
                        "reference_world_steps_per_s": ref_sps, "measured_steps": steps})
        rows.append([str(W), f"{fast_sps:,.0f}", f"{fast_sps / W:,.1f}",
                     f"{ref_sps:,.0f}" if ref_sps else "-", f"{fast_sps / ref_sps:,.0f}x" if ref_sps else "-"])
        print(f"  W={W}: {fast_sps:,.0f} world-steps/s", flush=True)
    print()
    print(f"full step (dynamics, links, reward, observations, state, autoreset), "
          f"{config.n_uavs} UAVs, {config.n_ground} GPs, {config.n_nfz} NFZs, fixed random actions")
    print(f"machine: {machine['cpu']}, {machine['cores']} cores, Taichi threads {machine['taichi_threads']}")
    print(format_table(["worlds", "Taichi world-steps/s", "Taichi steps/s", "NumPy ref world-steps/s", "speed-up"],
                       rows))
    write_json(args.json, {"machine": machine, "config": config.to_dict(), "results": results})
    return 0


def _cmd_bench_profile(args) -> int:
    from tirelay.bench import machine_description, profile_step
    from tirelay.tables import format_table

    config = load_config(args)
    worlds = [1, 4096, 65536] if args.worlds == DEFAULT_BENCH_WORLDS else args.worlds
    machine = machine_description()
    out = {}
    for W in worlds:
        rows = profile_step(config, W, args.seconds)
        out[str(W)] = rows
        total = sum(r["us_per_step"] for r in rows)
        print(f"\n{W} world(s): {total:,.1f} us per step = {1e6 * W / total:,.0f} world-steps/s")
        print(format_table(["phase", "us/step", "ns/world-step", "share"],
                           [[r["phase"], f"{r['us_per_step']:,.1f}", f"{r['ns_per_world_step']:,.1f}",
                             f"{100 * r['share']:.0f}%"] for r in rows]))
    print(f"\nmachine: {machine['cpu']}, {machine['cores']} cores, Taichi threads {machine['taichi_threads']}; "
          "a phase's cost is what it adds to the step compiled with the phases above it (fastest single "
          "step over 10 interleaved rounds); autoreset is a full reset / max_steps; small negatives are noise")
    write_json(args.json, {"machine": machine, "config": config.to_dict(), "profile": out})
    return 0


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
