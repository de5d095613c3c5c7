"""Evaluated return of BenchMARL's MAPPO and IPPO on tirelay's default world (docs/benchmarl.md).

    python docs/benchmarks/benchmarl_returns.py --algo mappo --seed 0   # one sitting; again until it writes its JSON
    python docs/benchmarks/benchmarl_returns.py --tirelay               # tirelay's MAPPO (3 seeds) and the heuristic
    python docs/benchmarks/benchmarl_returns.py --table                 # the table from the JSON files

BenchMARL's default yaml configs (experiment, algorithm, 2x256 tanh MLP for actor and critic),
except: loggers = [csv] (its default also asks for wandb), save_folder, checkpoint_interval =
120,000 frames and checkpoint_at_end = True (to resume a killed run and to evaluate the final
policy). max_n_frames stays BenchMARL's default, 3,000,000. A BenchMARL frame on this task is one
world-step (one step of all N UAVs of one world: BenchMARL counts `batch.numel()` of a batch of
shape (worlds, steps)), the unit of tirelay's `--steps`.

A run trains in sittings of at most --segment frames, each resumed from BenchMARL's own latest
checkpoint in runs/benchmarl/<algo>-seed<k>/; a sitting that resumes at F frames seeds its
Experiment with seed + F, since BenchMARL's checkpoint holds neither torch's RNG nor the worlds, and
the same seed would replay the first sitting's worlds and noise.

Each final policy acts deterministically (ExplorationType.DETERMINISTIC, as BenchMARL's own
evaluation: the TanhNormal's loc through its tanh into the action box) in `tirelay eval`'s
evaluation: `tirelay.train.evaluate.evaluate`, the first episode of each of --episodes fresh
worlds seeded EVAL_SEED (1,000,003) and up; every 300,000 frames' checkpoint on the first
--curve-episodes of them. One JSON per run, docs/results/benchmarl/algo=<algo>,seed=<k>.json,
written atomically when it is done (a run with a JSON is skipped). --tirelay runs `tirelay train`
and `tirelay eval` as a user would (tirelay-mappo-train.json, tirelay-mappo.json, heuristic.json).
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import time
from pathlib import Path

import torch

RESULTS = Path("docs/results/benchmarl")
RUNS = Path("runs/benchmarl")
CURVE_EVERY = 300_000  # frames between the learning curve's points (each sitting's end by default)
CHECKPOINT_EVERY = 120_000  # frames (BenchMARL's evaluation_interval); a multiple of its 6,000 per iteration


def experiment_config(folder: Path, frames: int, restore: Path | None):
    from benchmarl.experiment import ExperimentConfig

    c = ExperimentConfig.get_from_yaml()
    c.loggers = ["csv"]
    c.save_folder = str(folder)
    c.max_n_frames = frames
    c.checkpoint_interval, c.checkpoint_at_end = CHECKPOINT_EVERY, True
    c.restore_file = None if restore is None else str(restore)
    return c


def make_experiment(algo: str, seed: int, folder: Path, frames: int, restore: Path | None):
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment
    from benchmarl.models import MlpConfig

    from tirelay.benchmarl import RelayTask

    algorithm = {"mappo": MappoConfig, "ippo": IppoConfig}[algo].get_from_yaml()
    return Experiment(task=RelayTask.DEFAULT.get_task(), algorithm_config=algorithm,
                      model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                      seed=seed, config=experiment_config(folder, frames, restore))


def latest_checkpoint(folder: Path) -> Path | None:
    """BenchMARL's newest checkpoint_<frames>.pt under folder/<experiment>/checkpoints/."""
    found = sorted(folder.glob("*/checkpoints/checkpoint_*.pt"), key=frames_of)
    return found[-1] if found else None


class BenchmarlPolicy:
    """A BenchMARL experiment's policy as a tirelay policy: `policy(env)` -> (W, N, A) actions."""

    def __init__(self, experiment) -> None:
        self.policy = experiment.policy
        (self.group,) = experiment.group_map  # tirelay's one group, "agents"

    @torch.no_grad()
    def __call__(self, env) -> torch.Tensor:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        W, N = env.obs.shape[:2]
        td = TensorDict({self.group: TensorDict({"observation": env.obs.clone()}, batch_size=(W, N))},
                        batch_size=(W,))
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.policy(td).get((self.group, "action")).contiguous()


def run(algo: str, seed: int, frames: int, segment: int, episodes: int, curve_episodes: int, results: Path,
        runs: Path) -> None:
    """Train (on from the latest checkpoint, at most `segment` frames), then evaluate once at `frames`."""
    from tirelay.config import RelayConfig
    from tirelay.io import atomic_write_json
    from tirelay.train.evaluate import EVAL_SEED, evaluate

    out = results / f"algo={algo},seed={seed}.json"
    if out.exists():
        print(f"{out} exists: skipped")
        return
    folder = runs / f"{algo}-seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    segments_path = folder / "segments.json"  # wall and CPU time of each sitting that reached its end
    segments = json.loads(segments_path.read_text()) if segments_path.exists() else []
    restore = latest_checkpoint(folder)
    done = frames_of(restore)
    if done < frames:
        until = min(frames, done + segment)
        print(f"{algo} seed {seed}: training from {done:,} to {until:,} of {frames:,} frames", flush=True)
        t0, cpu0 = time.perf_counter(), time.process_time()
        # A resumed sitting seeds torch and its worlds with seed + frames done, so it does not
        # replay the first sitting's worlds and noise (BenchMARL's checkpoint holds neither).
        make_experiment(algo, seed + done, folder, until, restore).run()
        segments.append({"from_frames": done, "to_frames": until, "seed": seed + done,
                         "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - cpu0})
        atomic_write_json(segments_path, segments)
        restore = latest_checkpoint(folder)
        if until < frames:
            print(f"{algo} seed {seed}: {until:,} of {frames:,} frames; run again to go on")
            return
    experiment = make_experiment(algo, seed, folder, frames, restore)  # the final policy, reloaded
    cfg = RelayConfig()
    t1 = time.perf_counter()
    stats = evaluate(cfg, lambda s: BenchmarlPolicy(experiment), episodes, EVAL_SEED)
    curve = []  # every CURVE_EVERY frames on the first of the same worlds: had the return flattened?
    for path in sorted(folder.glob("*/checkpoints/checkpoint_*.pt"), key=frames_of):
        if frames_of(path) % CURVE_EVERY == 0 and frames_of(path) < frames:
            earlier = make_experiment(algo, seed, folder, frames, path)
            r = evaluate(cfg, lambda s: BenchmarlPolicy(earlier), curve_episodes, EVAL_SEED).summary()["return"]
            curve.append({"frames": frames_of(path), "return": r["mean"], "ci95": r["ci95"], "episodes": r["n"]})
    final = stats.summary()["return"]
    curve.append({"frames": experiment.total_frames, "return": final["mean"], "ci95": final["ci95"],
                  "episodes": final["n"]})
    result = {"algo": algo, "seed": seed, "frames": experiment.total_frames, "frame": "one world-step",
              "train_time_s": experiment.total_time,  # BenchMARL's own sum of its iterations' times
              "wall_s": sum(g["wall_s"] for g in segments),
              "cpu_s": sum(g.get("cpu_s", float("nan")) for g in segments),
              "segments": segments,
              "eval_episodes": episodes, "eval_seed": EVAL_SEED, "eval_wall_s": time.perf_counter() - t1,
              "deterministic": True, "curve": curve, "checkpoint": str(restore),
              "torch_threads": torch.get_num_threads(),
              "versions": versions(), "config": cfg.to_dict(), "metrics": stats.summary()}
    atomic_write_json(out, result)
    r = result["metrics"]["return"]
    print(f"{algo} seed {seed}: return {r['mean']:.2f} ± {r['ci95']:.2f} over {episodes} episodes -> {out}")


def frames_of(checkpoint: Path | None) -> int:
    return int(re.search(r"checkpoint_(\d+)\.pt$", checkpoint.name).group(1)) if checkpoint else 0


def versions() -> dict[str, str]:
    from importlib.metadata import version

    return {p: version(p) for p in ("torch", "benchmarl", "torchrl", "tensordict", "tirelay")}


def tirelay_rows(frames: int, seeds: int, episodes: int, results: Path, runs: Path) -> None:
    """tirelay's MAPPO at its defaults for the same budget, and the heuristic, on the same worlds:
    `tirelay train` and `tirelay eval` as a user runs them, timed (wall and the children's CPU)."""
    import resource
    import subprocess
    import sys

    from tirelay.io import atomic_write_json

    tirelay = [sys.executable, "-m", "tirelay.cli"]
    out, record = runs / "tirelay-mappo", results / "tirelay-mappo-train.json"
    if not record.exists():
        t0 = time.perf_counter()
        resume = ["--resume"] if (out / "checkpoint.pt").exists() else []
        subprocess.run([*tirelay, "train", "--algo", "mappo", "--steps", str(frames), "--seeds", str(seeds),
                        "--out", str(out), "--no-progress", *resume], check=True)
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        with open(out / "metrics.csv") as f:
            last = f.readlines()[-1].split(",")  # iteration, seed, env_steps, wall_s, ...
        atomic_write_json(record, {"command": f"tirelay train --algo mappo --steps {frames} --seeds {seeds}",
                                   "world_steps": int(last[2]), "seeds": seeds, "train_wall_s": float(last[3]),
                                   "wall_s": time.perf_counter() - t0, "cpu_s": usage.ru_utime + usage.ru_stime,
                                   "resumed": bool(resume)})
    subprocess.run([*tirelay, "eval", "--checkpoint", str(out), "--replica", "all", "--episodes", str(episodes),
                    "--json", str(results / "tirelay-mappo.json")], check=True)
    subprocess.run([*tirelay, "eval", "--policy", "heuristic", "--episodes", str(episodes),
                    "--json", str(results / "heuristic.json")], check=True)


def table(results: Path) -> None:
    """The docs table from the result files: one row per learner (mean ± t-CI over seeds), the heuristic."""
    from tirelay.train.evaluate import mean_ci_t

    def load(name: str):
        path = results / name
        return json.loads(path.read_text()) if path.exists() else None

    print("| policy | world-steps per seed | return: mean ± 95% CI | per seed | world-steps per CPU-s "
          "| wall, CPU per seed |\n|---|---|---|---|---|---|")

    def row(name: str, per_seed: list[float], steps: str, speed: str, cost: str) -> None:
        c = mean_ci_t(per_seed)
        print(f"| {name} | {steps} | {c['mean']:.1f} ± {c['ci95']:.1f} | {', '.join(f'{v:.1f}' for v in per_seed)} "
              f"| {speed} | {cost} |")

    for algo in ("mappo", "ippo"):
        runs = sorted(results.glob(f"algo={algo},seed=*.json"), key=lambda p: int(p.stem.split("seed=")[1]))
        res = [json.loads(p.read_text()) for p in runs]
        if res:
            fps = sum(r["frames"] for r in res) / sum(r["cpu_s"] for r in res)
            cost = (f"{statistics.mean(r['wall_s'] for r in res) / 3600:.1f} h, "
                    f"{statistics.mean(r['cpu_s'] for r in res) / 3600:.1f} h")
            row(f"BenchMARL {algo.upper()} (defaults)", [r["metrics"]["return"]["mean"] for r in res],
                f"{res[0]['frames']:,}", f"{fps:,.0f}", cost)
    tl, record = load("tirelay-mappo.json"), load("tirelay-mappo-train.json")
    if tl and record:
        per_seed = [m["return"]["mean"] for m in tl["metrics"].values()]
        fps = record["world_steps"] * record["seeds"] / record["cpu_s"]
        cost = f"{record['wall_s'] / 60 / record['seeds']:.0f} min, {record['cpu_s'] / 60 / record['seeds']:.0f} min"
        row("tirelay MAPPO (defaults)", per_seed, f"{record['world_steps']:,}", f"{fps:,.0f}", cost)
    h = load("heuristic.json")
    if h:
        r = h["metrics"]["heuristic"]["return"]
        print(f"| heuristic | - | {r['mean']:.1f} ± {r['ci95']:.1f} (over episodes) | - | - | - |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", choices=("mappo", "ippo"), default="mappo")
    ap.add_argument("--seed", type=int, default=0, help="BenchMARL's experiment seed (also its worlds' seed)")
    ap.add_argument("--frames", type=int, default=3_000_000, help="max_n_frames (BenchMARL's default)")
    ap.add_argument("--segment", type=int, default=CURVE_EVERY,
                    help=f"most frames trained in one sitting (default {CURVE_EVERY:,}; run again to go on)")
    ap.add_argument("--episodes", type=int, default=1000, help="evaluation episodes (tirelay eval's default)")
    ap.add_argument("--curve-episodes", type=int, default=256,
                    help="evaluation episodes at each earlier sitting's end (default 256)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--tirelay", action="store_true",
                    help="the table's other rows: tirelay's MAPPO (--frames, --seeds) and the heuristic")
    ap.add_argument("--seeds", type=int, default=3, help="tirelay MAPPO's replicas with --tirelay (default 3)")
    ap.add_argument("--table", action="store_true", help="print the table from the result files")
    ap.add_argument("--results", type=Path, default=RESULTS, help=f"result folder (default {RESULTS})")
    ap.add_argument("--runs", type=Path, default=RUNS, help=f"BenchMARL run folders (default {RUNS})")
    args = ap.parse_args()
    if args.table:
        table(args.results)
        return
    if args.tirelay:
        tirelay_rows(args.frames, args.seeds, args.episodes, args.results, args.runs)
        return
    torch.set_num_threads(args.threads)
    run(args.algo, args.seed, args.frames, args.segment, args.episodes, args.curve_episodes, args.results, args.runs)


if __name__ == "__main__":
    main()
