"""Frames/s of BenchMARL's MAPPO on the tirelay task at tirelay's default MAPPO sizes (docs/benchmarl.md).

    python docs/benchmarks/benchmarl_tirelay.py --iterations 4
    tirelay bench train --algo mappo --seeds 1 --iterations 3 --no-roofline   # tirelay's own, same sizes

256 worlds x 32 steps = 8,192 frames per iteration, 5 passes of 2 minibatches of 4,096 frames,
2x64 tanh MLPs (actor parameters shared across UAVs, as BenchMARL's default), one torch thread,
no evaluation; prints the median frames/s of iterations 2.. (the first builds the buffers).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import torch
from benchmarl.algorithms import MappoConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import MlpConfig

from tirelay.benchmarl import RelayTask


class IterationClock(Callback):
    def __init__(self) -> None:
        super().__init__()
        self.stamps: list[float] = []

    def on_batch_collected(self, batch) -> None:
        self.stamps.append(time.perf_counter())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--worlds", type=int, default=256)
    ap.add_argument("--steps", type=int, default=32)
    args = ap.parse_args()
    torch.set_num_threads(1)
    frames = args.worlds * args.steps
    c = ExperimentConfig.get_from_yaml()
    c.loggers, c.evaluation, c.render, c.save_folder = [], False, False, tempfile.mkdtemp()
    c.max_n_frames = frames * args.iterations
    c.on_policy_collected_frames_per_batch, c.on_policy_n_envs_per_worker = frames, args.worlds
    c.on_policy_n_minibatch_iters, c.on_policy_minibatch_size = 5, frames // 2
    c.lr = 5e-4
    mlp = MlpConfig.get_from_yaml()
    mlp.num_cells = [64, 64]
    clock = IterationClock()
    Experiment(task=RelayTask.DEFAULT.get_task(), algorithm_config=MappoConfig.get_from_yaml(), model_config=mlp,
               critic_model_config=mlp, seed=0, config=c, callbacks=[clock]).run()
    # batch k is collected at stamps[k]; one iteration = update k-1 + collection k
    per_iter = [b - a for a, b in zip(clock.stamps[1:], clock.stamps[2:])]
    print(f"BenchMARL MAPPO on tirelay: {frames} frames/iteration, median {frames / statistics.median(per_iter):,.0f} "
          f"frames/s over {len(per_iter)} iterations ({', '.join(f'{frames / t:,.0f}' for t in per_iter)})")


if __name__ == "__main__":
    main()
