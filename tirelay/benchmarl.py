"""tirelay as a BenchMARL task (optional extra: pip install 'tirelay[benchmarl]'); docs/benchmarl.md.

    from tirelay.benchmarl import RelayTask, relay_task
    task = RelayTask.DEFAULT.get_task()       # RelayConfig's defaults: 3 UAVs, 5 GPs
    task = RelayTask.FIG7.get_task()          # the paper's Fig. 7 world: 5 UAVs, 7 GPs
    task = relay_task("world.toml", n_uavs=4) # any RelayConfig: a TOML file and/or fields
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), ...).run()

A task's config is a dict of RelayConfig fields, plus an optional "toml" key naming a config
file the fields are applied on top of; the defaults stay in RelayConfig (one home). The env is
`tirelay.torchrl.RelayTorchRLEnv`: one group "agents" of N UAVs, the global "state" for
centralised critics, continuous actions only, episodes of the config's max_steps.

Importing this module adds the tasks to BenchMARL's registry as "tirelay/default" and
"tirelay/fig7", which is what its Hydra loader and `reload_experiment_from_file` look up;
`python -m tirelay.benchmarl algorithm=mappo task=tirelay/fig7` is BenchMARL's own Hydra entry
point (benchmarl/run.py) with tirelay's task configs on the search path.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable

from benchmarl.environments import task_config_registry
from benchmarl.environments.common import Task, TaskClass
from benchmarl.utils import _read_yaml_config
from torchrl.data import Composite
from torchrl.envs import EnvBase

from tirelay.config import RelayConfig

CONF_DIR = Path(__file__).parent / "benchmarl_conf"
"""Hydra config folder holding task/tirelay/<variant>.yaml (added to Hydra's search path by main)."""


def config_from_task(config: dict[str, Any]) -> RelayConfig:
    """The RelayConfig a task config names: the "toml" file's (or the defaults), then the fields."""
    fields = dict(config)
    path = fields.pop("toml", None)
    base = RelayConfig.from_toml(path) if path else RelayConfig()
    return RelayConfig.from_dict({**base.to_dict(), **fields}) if fields else base


class RelayTaskClass(TaskClass):
    """BenchMARL's TaskClass over RelayTorchRLEnv (W worlds = BenchMARL's num_envs)."""

    def relay_config(self) -> RelayConfig:
        return config_from_task(self.config)

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device) -> Callable[[], EnvBase]:
        from tirelay.torchrl import RelayTorchRLEnv

        if not continuous_actions:
            raise ValueError("tirelay's actions are continuous (a_x, a_y, a_p[, a_z]); got "
                             "continuous_actions=False (pick an algorithm with continuous actions)")
        cfg = self.relay_config()  # resolved here, so a bad field fails before any env is made
        return lambda: RelayTorchRLEnv(cfg, num_worlds=num_envs, seed=0 if seed is None else seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return env.config.max_steps

    def has_render(self, env: EnvBase) -> bool:
        return False  # tirelay renders with `tirelay render`, not through env.render()

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {env.group: [f"uav_{i}" for i in range(env.config.n_uavs)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]  # BenchMARL wants only the groups here; the state is state_spec's
        return spec

    def state_spec(self, env: EnvBase) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def info_spec(self, env: EnvBase) -> None:
        return None

    def action_mask_spec(self, env: EnvBase) -> None:
        return None

    @staticmethod
    def env_name() -> str:
        return "tirelay"


class RelayTask(Task):
    """tirelay's BenchMARL tasks; `get_task()` reads benchmarl_conf/task/tirelay/<name>.yaml."""

    DEFAULT = None
    FIG7 = None

    @staticmethod
    def associated_class():
        return RelayTaskClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        # BenchMARL's version reads its own conf folder; ours live beside this module.
        yaml = CONF_DIR / "task" / "tirelay" / f"{self.name.lower()}.yaml" if path is None else path
        return self.get_task(config=_read_yaml_config(str(yaml)))


def relay_task(source: RelayConfig | str | Path | None = None, **fields: Any) -> RelayTaskClass:
    """A BenchMARL task for any world: a RelayConfig, or a TOML path, or neither, then fields on top.

    The config is stored resolved (every field), so a checkpoint's config.pkl rebuilds the same
    world without the TOML file.
    """
    if isinstance(source, RelayConfig):
        base = source
    elif source is not None:
        base = RelayConfig.from_toml(source)
    else:
        base = RelayConfig()
    cfg = base.replace(**fields) if fields else base
    return RelayTask.DEFAULT.get_task(config=cfg.to_dict())


task_config_registry.update({f"tirelay/{t.name.lower()}": t for t in RelayTask})


def main(argv: list[str] | None = None) -> None:
    """BenchMARL's Hydra entry point (benchmarl.run) with tirelay's task configs on the search path."""
    from benchmarl.run import hydra_experiment

    args = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("hydra.searchpath") for a in args):
        args.append(f"hydra.searchpath=[file://{CONF_DIR}]")
    sys.argv = [sys.argv[0], *args]  # hydra.main reads its overrides from sys.argv
    hydra_experiment()


if __name__ == "__main__":
    main()
