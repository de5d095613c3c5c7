"""BenchMARL's MAPPO on a VMAS task at the settings of docs/examples/torchrl_mappo.py:
256 envs x 32 steps = 8192 frames per iteration, 4 passes of 2048-frame minibatches, 2x64
tanh MLPs, one torch thread. BenchMARL needs its own environment (it asks for torch 2.14.1
and torchrl 0.11; docs/torchrl.md):

    python -m venv /tmp/bm && /tmp/bm/bin/pip install torch==2.14.1 && /tmp/bm/bin/pip install benchmarl vmas
    /tmp/bm/bin/python docs/benchmarks/benchmarl_vmas.py navigation   # or balance
"""

import sys
import tempfile
import time

import torch
from benchmarl.algorithms import MappoConfig
from benchmarl.environments import VmasTask
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

torch.set_num_threads(1)


def run(task_name: str, iters: int) -> float:
    """Wall seconds of a BenchMARL MAPPO run of `iters` iterations (no evaluation, logging or checkpoints)."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = "cpu"
    cfg.buffer_device = "cpu"
    cfg.on_policy_collected_frames_per_batch = 8192
    cfg.on_policy_n_envs_per_worker = 256
    cfg.on_policy_n_minibatch_iters = 4
    cfg.on_policy_minibatch_size = 2048
    cfg.max_n_frames = 8192 * iters
    cfg.max_n_iters = None
    cfg.evaluation = False
    cfg.render = False
    cfg.loggers = []
    cfg.checkpoint_interval = 0
    cfg.checkpoint_at_end = False
    cfg.create_json = False
    cfg.save_folder = tempfile.mkdtemp()
    cfg.lr = 3e-4
    task = getattr(VmasTask, task_name.upper()).get_from_yaml()
    task.config["max_steps"] = 200
    model = MlpConfig(num_cells=[64, 64], layer_class=torch.nn.Linear, activation_class=torch.nn.Tanh)
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=model,
                     critic_model_config=model, seed=0, config=cfg)
    t0 = time.perf_counter()
    exp.run()
    return time.perf_counter() - t0


if __name__ == "__main__":
    task = sys.argv[1] if len(sys.argv) > 1 else "navigation"
    t1 = run(task, 1)  # set-up and one iteration
    t7 = run(task, 7)
    print(f"BenchMARL MAPPO on VMAS {task}: {6 * 8192 / (t7 - t1):,.0f} frames/s (iterations 2..7; "
          f"one iteration alone {t1:.1f} s)")
