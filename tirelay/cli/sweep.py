"""The sweep commands: `sweep`, `sweep-run` (one run's worker) and `report`."""

from __future__ import annotations

import argparse
from pathlib import Path

from tirelay import locks
from tirelay.cli.options import positive_count

SWEEP_EPILOG = """\
examples:
  tirelay sweep fig3 --dry-run                 # the plan, what is finished, the estimated cost
  tirelay sweep fig3 --budget quick --jobs 2   # bundled sweep; runs in runs/fig3-quick/
  tirelay sweep my_sweep.toml --out runs/mine  # your own sweep file (docs/sweeps.md)
  tirelay sweep fig3 --ray 127.0.0.1:6379      # one Ray task per run on a cluster
  tirelay report runs/fig3-quick               # figures and report.md

Rerunning the same command skips finished runs (those with result.json) and resumes the
others from their last checkpoint. Two sweeps on one folder split its runs: each skips the
runs the other holds and, once its own are done, waits for those. Ctrl-C (or SIGTERM) passes the signal to the running
workers, which stop at an iteration boundary with a checkpoint; the same command resumes
everything. Bundled sweeps: fig3 (fig4), fig5, fig6 (fig8), fig7,
fig10, fig11a, fig11b (the paper); scaling, a2g (beyond it); lanes (a check of
the update lanes, issue 14).
"""


def register(sub, bench_sub) -> None:
    p = sub.add_parser("sweep", help="train and evaluate a grid of runs from a sweep file (resumable)",
                       description="Plan the runs of a sweep file, train the unfinished ones (resuming from "
                                   "checkpoints), evaluate each final policy and store result.json per run.",
                       epilog=SWEEP_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", nargs="?", metavar="FILE.toml",
                   help="a sweep file, or the name of a bundled one (fig3, fig5, ...)")
    p.add_argument("--budget", metavar="NAME", help="which [budget.NAME] to use (default: quick, or the only one)")
    p.add_argument("--out", metavar="DIR", help="sweep folder (default: runs/NAME-BUDGET)")
    p.add_argument("--jobs", type=positive_count, default=1, metavar="J",
                   help="runs trained at once locally (default 1)")
    p.add_argument("--ray", metavar="ADDRESS", help="submit the runs as Ray tasks to the cluster at ADDRESS "
                                                    "(e.g. 127.0.0.1:6379 or auto); --jobs then caps tasks in flight")
    p.add_argument("--dry-run", action="store_true", help="print the plan and the estimated cost; write nothing")
    p.add_argument("--list", action="store_true", help="list the bundled sweep files")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("sweep-run", help="the worker of one run of a sweep folder (started by `tirelay sweep`)",
                       description="The worker of one run: trains it (resuming from its checkpoint if any), "
                                   "evaluates its final policy and writes result.json.")
    p.add_argument("sweep_dir", metavar="SWEEP_DIR", help="the sweep folder (holds sweep.json)")
    p.add_argument("run", metavar="RUN", help="the run's name (its folder in SWEEP_DIR)")
    p.set_defaults(func=_cmd_sweep_run, heavy=True)

    p = sub.add_parser("report", help="figures and a Markdown report of one or more sweep folders",
                       description="Learning curves (mean, 95% CI band over seeds), reward terms, "
                                   "generalisation curves and report.md with average rewards, leads over "
                                   "MAPPO, t-tests and the paper's values side by side.")
    p.add_argument("sweep_dirs", nargs="+", metavar="SWEEP_DIR", help="sweep folders written by `tirelay sweep`")
    p.add_argument("--out", metavar="DIR", help="where report.md and the PNGs go (default: SWEEP_DIR/report; "
                                                "required for several sweeps)")
    p.set_defaults(func=_cmd_report)


def _cmd_sweep(args) -> int:
    from tirelay.tables import format_table
    from tirelay.train.experiments import sweep_exec as ex
    from tirelay.train.experiments.sweep import bundled_dir, bundled_names, plan_sweep, resolve_sweep_file

    if args.list:
        for name in bundled_names():
            print(f"{name:8s} {bundled_dir() / (name + '.toml')}")
        return 0
    if not args.file:
        raise ValueError("give a sweep file or a bundled name (tirelay sweep --list)")
    if args.ray:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise ValueError("--ray needs the ray package, which is not installed here "
                             "(pip install -e '.[ray]'), or run locally with --jobs")
    plan = plan_sweep(resolve_sweep_file(args.file), args.budget)
    out = Path(args.out) if args.out else Path("runs") / f"{plan.name}-{plan.budget}"
    states = {}
    for run in plan.runs:
        ex.check_run_folder(out, run)
        states[run.name] = ex.run_state(out, run)
    rows, total = [], 0.0
    for run in plan.runs:
        st = states[run.name]
        est = ex.estimate_seconds(plan, run) if st in ("new", "resume") else 0.0
        total += est
        pid = locks.holder(out / run.name) if st != "finished" else None
        rows.append([run.name, st if pid is None else f"{st}, held by process {pid or '?'}",
                     run.train.get("seeds", "?"), f"{run.train.get('steps', 0):,}", f"{est / 60:.1f}" if est else "-"])
    print(f"sweep {plan.name}, budget {plan.budget}: {len(plan.runs)} runs in {out}/"
          + (f" ({plan.budget_description})" if plan.budget_description else ""))
    print(format_table(["run", "state", "seeds", "steps/seed", "est. min"], rows))
    print(f"estimated {total / 60:.0f} min of training and evaluation at --jobs 1 on the 2-core development "
          "machine (docs/sweeps.md)")
    if args.dry_run:
        return 0
    out.mkdir(parents=True, exist_ok=True)
    for note in ex.prepare_sweep_dir(out, plan):
        print(note)
    todo = [r.name for r in plan.runs if states[r.name] in ("new", "resume")]
    if args.ray:  # Ctrl-C / SIGTERM: both raise Interrupted once the workers stopped
        codes = ex.run_ray(out, todo, args.ray, args.jobs if args.jobs > 1 else None)
    else:
        codes = ex.run_local(out, todo, args.jobs)
    failed = sorted(n for n, rc in codes.items() if rc not in (0, ex.HELD_EXIT))
    finished = [r.name for r in plan.runs if ex.run_state(out, r) == "finished"]
    elsewhere = sorted(n for n, rc in codes.items() if rc == ex.HELD_EXIT and n not in finished)
    print(f"\n{len(finished)}/{len(plan.runs)} runs finished in {out}/"
          + (f"; {len(failed)} failed: {', '.join(failed)} (see {out}/logs/)" if failed else "")
          + (f"; {len(elsewhere)} held by other processes: {', '.join(elsewhere)} (rerun the sweep once they "
             "are done)" if elsewhere else ""))
    print(f"report: tirelay report {out}")
    return 1 if failed else 0


def _cmd_sweep_run(args) -> int:
    from tirelay.train.experiments.sweep_exec import worker

    return worker(args.sweep_dir, args.run)


def _cmd_report(args) -> int:
    from tirelay.train.experiments.report import write_report

    dirs = [Path(d) for d in args.sweep_dirs]
    if len(dirs) > 1 and not args.out:
        raise ValueError("several sweep folders need --out DIR for the combined report")
    out = Path(args.out) if args.out else dirs[0] / "report"
    path = write_report(dirs, out)
    print(f"wrote {path} and its figures in {out}/")
    return 0
