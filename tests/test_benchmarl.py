"""tirelay.benchmarl: BenchMARL's own Experiment trains on the tirelay task (an on-policy and an
off-policy algorithm), checkpoints and resumes by BenchMARL's mechanism, and runs the snippet
of docs/benchmarl.md and its Hydra entry point. Tiny sizes: 8 worlds, 8-step episodes."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("benchmarl")

from benchmarl.algorithms import MappoConfig, MasacConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models import MlpConfig  # noqa: E402

from tirelay.benchmarl import RelayTask, main, relay_task  # noqa: E402
from tirelay.config import RelayConfig  # noqa: E402

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarl.md"
FRAMES = 128  # per iteration: 8 worlds x 16 steps


def tiny_config(folder: Path) -> ExperimentConfig:
    c = ExperimentConfig.get_from_yaml()
    c.loggers, c.save_folder, c.render = [], str(folder), False
    c.max_n_frames, c.checkpoint_at_end = 2 * FRAMES, True
    c.evaluation, c.evaluation_interval, c.evaluation_episodes = True, 2 * FRAMES, 2
    c.on_policy_collected_frames_per_batch, c.on_policy_n_envs_per_worker = FRAMES, 8
    c.on_policy_minibatch_size, c.on_policy_n_minibatch_iters = 64, 2
    c.off_policy_collected_frames_per_batch, c.off_policy_n_envs_per_worker = FRAMES, 8
    c.off_policy_n_optimizer_steps, c.off_policy_train_batch_size, c.off_policy_memory_size = 4, 32, 1024
    return c


def tiny_mlp() -> MlpConfig:
    m = MlpConfig.get_from_yaml()
    m.num_cells = [16]
    return m


def policy_params(experiment: Experiment) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in experiment.policy.named_parameters()}


def test_the_tasks_name_the_worlds_group_specs_and_episode_length():
    task = RelayTask.FIG7.get_task()
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    cfg = env.config
    assert (cfg.n_uavs, cfg.n_ground) == (5, 7)
    assert task.group_map(env) == {"agents": [f"uav_{i}" for i in range(5)]}
    assert task.observation_spec(env)["agents", "observation"].shape == (5, cfg.obs_dim)
    assert "state" not in task.observation_spec(env).keys()
    assert task.state_spec(env)["state"].shape == (cfg.state_dim,)
    assert task.action_spec(env)["agents", "action"].shape == (5, cfg.act_dim)
    assert task.max_steps(env) == cfg.max_steps
    assert RelayTask.DEFAULT.get_task().relay_config() == RelayConfig()
    assert not task.supports_discrete_actions()


def test_relay_task_takes_a_toml_file_and_fields_on_top(tmp_path):
    path = tmp_path / "world.toml"
    RelayConfig(n_uavs=4, n_ground=6).to_toml(path)
    task = relay_task(path, max_steps=9)
    assert task.relay_config() == RelayConfig(n_uavs=4, n_ground=6, max_steps=9)
    path.unlink()  # the task keeps the resolved fields, not the file
    assert task.relay_config().n_uavs == 4
    assert RelayTask.DEFAULT.get_task({"toml": None, "n_uavs": 2}).relay_config().n_uavs == 2
    with pytest.raises(ValueError, match="n_uav"):
        relay_task(n_uav=4).get_env_fun(1, True, 0, "cpu")


@pytest.mark.parametrize("algorithm", [MappoConfig, MasacConfig], ids=["mappo", "masac"])
def test_an_experiment_resumes_from_its_checkpoint_with_the_same_policy_and_frame_count(tmp_path, algorithm):
    experiment = Experiment(task=relay_task(n_uavs=2, n_ground=3, max_steps=8),
                            algorithm_config=algorithm.get_from_yaml(), model_config=tiny_mlp(),
                            critic_model_config=tiny_mlp(), seed=0, config=tiny_config(tmp_path))
    initial = policy_params(experiment)
    experiment.run()
    assert (experiment.total_frames, experiment.n_iters_performed) == (2 * FRAMES, 2)
    trained = policy_params(experiment)
    assert any(not torch.equal(initial[k], trained[k]) for k in trained)  # it learned something
    checkpoint = experiment.folder_name / "checkpoints" / f"checkpoint_{2 * FRAMES}.pt"
    assert checkpoint.exists()

    restored = Experiment.reload_from_file(str(checkpoint), experiment_patch={"max_n_frames": 3 * FRAMES})
    assert restored.folder_name == experiment.folder_name
    assert (restored.total_frames, restored.n_iters_performed) == (2 * FRAMES, 2)
    params = policy_params(restored)
    assert params.keys() == trained.keys() and all(torch.equal(params[k], trained[k]) for k in trained)
    restored.run()
    assert (restored.total_frames, restored.n_iters_performed) == (3 * FRAMES, 3)  # it went on, not over


def first_python_block(text: str) -> str:
    return re.search(r"```python\n(.*?)```", text, re.S).group(1)


@pytest.mark.slow  # ~17 s here (its 256x256 MLPs and a 200-step evaluation)
def test_the_snippet_in_docs_benchmarl_runs(tmp_path, monkeypatch):
    code = first_python_block(DOC.read_text())
    # BenchMARL's default iteration (6,000 frames, 45 passes of 400-frame minibatches) takes minutes here
    tiny = ("config.max_n_frames = 256; config.on_policy_collected_frames_per_batch = 256; "
            "config.on_policy_n_envs_per_worker = 8; config.on_policy_n_minibatch_iters = 1; "
            "config.on_policy_minibatch_size = 128; config.evaluation_episodes = 2; config.evaluation_interval = 256")
    assert "config.max_n_frames = 600_000" in code
    monkeypatch.chdir(tmp_path)  # the csv logger writes beside the working directory
    scope: dict = {}
    exec(compile(code.replace("config.max_n_frames = 600_000", tiny), str(DOC), "exec"), scope)
    assert scope["experiment"].total_frames == 256
    assert list(tmp_path.glob("mappo_fig7_mlp_*/mappo_fig7_mlp_*/scalars/*.csv"))


def test_benchmarls_hydra_entry_point_runs_a_tirelay_task(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["tirelay.benchmarl"])
    main(["algorithm=mappo", "task=tirelay/fig7", "+task.max_steps=8", "experiment.loggers=[]",
          "experiment.evaluation=false", f"experiment.max_n_frames={FRAMES}",
          f"experiment.on_policy_collected_frames_per_batch={FRAMES}", "experiment.on_policy_n_envs_per_worker=8",
          "experiment.on_policy_minibatch_size=64", "experiment.on_policy_n_minibatch_iters=1",
          "model.num_cells=[16]", "critic_model.num_cells=[16]", "experiment.checkpoint_at_end=true"])
    checkpoints = list(tmp_path.glob(f"outputs/*/*/mappo_fig7_mlp_*/checkpoints/checkpoint_{FRAMES}.pt"))
    assert len(checkpoints) == 1
