"""Sweep files: a base env and train config, the runs to train, budgets and evaluation.

A sweep file is TOML (docs/sweeps.md has the full format):

    [sweep]    name, description, figures          what the sweep is
    [env]      RelayConfig fields                   the base world
    [train]    TrainConfig fields                   the base learner
    [[run]]    explicit runs: field = value, name, label
    [grid]     field = [values...]                  crossed with every [[run]] (or alone)
    [budget.NAME]  steps, seeds, other TrainConfig fields, episodes, [budget.NAME.grid]
    [evaluate] episodes, deterministic, seed, [evaluate.at] field = [values...]
    [paper]    the paper's reported values, shown beside ours in the report

`plan_sweep(path, budget)` turns it into a `SweepPlan`: one `RunPlan` per run, each with
its resolved RelayConfig and TrainConfig (precedence: [env]/[train] < [budget.NAME] <
[[run]] < [grid]). Every error names the file, the table and the key.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from tirelay.config import RelayConfig, did_you_mean, read_toml
from tirelay.types import POLICIES
from tirelay.train.config import FIELD_KINDS, TrainConfig
from tirelay.train.evaluate import EVAL_SEED
from tirelay.train.experiments.naming import format_value, pretty

ENV_FIELDS = tuple(f.name for f in fields(RelayConfig))
TRAIN_FIELDS = tuple(f.name for f in fields(TrainConfig))
# Bare names that resolve to another bundled sweep (the figure is drawn from its runs).
ALIASES = {"fig4": "fig3", "fig8": "fig6"}
RESERVED_NAMES = ("plans", "logs", "report")
DEFAULT_EPISODES = 256

_TOP = {"sweep": dict, "env": dict, "train": dict, "run": list, "grid": dict, "budget": dict,
        "evaluate": dict, "paper": dict}
_SWEEP_KEYS = {"name": str, "description": str, "figures": list}
_EVAL_KEYS = {"episodes": int, "deterministic": bool, "seed": int, "at": dict, "builtin": list}
_BUDGET_KEYS = {"description": str, "episodes": int, "grid": dict}  # plus TrainConfig fields
_PAPER_KEYS = {"figure": str, "average_reward": dict, "lead_over_mappo_pct": float, "decay_onset": dict,
               "note": str}
_RUN_KEYS = {"name": str, "label": str}  # plus env / train fields
_NAME_OK = re.compile(r"^[A-Za-z0-9_.=,+\-\[\]]+$")


class SweepError(ValueError):
    """A sweep file that cannot be planned: the message names the file, table and key."""


@dataclass
class RunPlan:
    """One run of a sweep: a normal trainer run folder `sweep_dir / name`."""

    name: str
    label: str
    params: dict[str, Any]  # the swept values, in name order
    env: dict[str, Any]  # RelayConfig.to_dict()
    train: dict[str, Any]  # TrainConfig.to_dict()

    @property
    def method(self) -> dict[str, Any]:
        """The swept learner fields (what a curve is labelled by)."""
        return {k: v for k, v in self.params.items() if k in TRAIN_FIELDS}

    @property
    def setting(self) -> dict[str, Any]:
        """The swept env fields (which world the run trained in)."""
        return {k: v for k, v in self.params.items() if k in ENV_FIELDS}

    def configs(self) -> tuple[RelayConfig, TrainConfig]:
        return RelayConfig.from_dict(self.env), TrainConfig.from_dict(self.train)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "label": self.label, "params": self.params, "env": self.env,
                "train": self.train}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RunPlan":
        return cls(d["name"], d["label"], d["params"], d["env"], d["train"])


@dataclass
class SweepPlan:
    name: str
    budget: str
    source: str
    runs: list[RunPlan]
    description: str = ""
    figures: list[str] = field(default_factory=list)
    evaluate: dict[str, Any] = field(default_factory=dict)  # episodes, deterministic, seed, at
    paper: dict[str, Any] = field(default_factory=dict)
    budget_description: str = ""

    def run(self, name: str) -> RunPlan:
        for r in self.runs:
            if r.name == name:
                return r
        raise SweepError(f"sweep {self.name} has no run {name!r}; its runs: {[r.name for r in self.runs]}")

    def to_dict(self) -> dict[str, Any]:
        return {"format": "tirelay-sweep", "version": 1, "name": self.name, "budget": self.budget,
                "budget_description": self.budget_description, "source": self.source,
                "description": self.description, "figures": self.figures, "evaluate": self.evaluate,
                "paper": self.paper, "runs": [r.to_dict() for r in self.runs]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SweepPlan":
        if d.get("format") != "tirelay-sweep":
            raise SweepError(f"not a tirelay sweep plan (format {d.get('format')!r})")
        return cls(d["name"], d["budget"], d["source"], [RunPlan.from_dict(r) for r in d["runs"]],
                   d.get("description", ""), d.get("figures", []), d.get("evaluate", {}), d.get("paper", {}),
                   d.get("budget_description", ""))


# ------------------------------------------------------------------ locating files
def bundled_dir() -> Path:
    """The sweep files shipped with tirelay (train/sweeps/)."""
    return Path(str(resources.files("tirelay.train") / "sweeps"))


def bundled_names() -> list[str]:
    return sorted(p.stem for p in bundled_dir().glob("*.toml"))


def resolve_sweep_file(arg: str) -> Path:
    """A path to a sweep file, or a bare bundled name such as `fig3`."""
    p = Path(arg)
    if p.exists():
        return p
    if p.suffix == "" and p.parent == Path("."):
        name = ALIASES.get(arg, arg)
        q = bundled_dir() / f"{name}.toml"
        if q.exists():
            return q
    raise FileNotFoundError(f"sweep file not found: {arg} (neither a file nor a bundled sweep; bundled: "
                            f"{', '.join(bundled_names())}; aliases: "
                            f"{', '.join(f'{a} -> {b}' for a, b in ALIASES.items())})")


# ------------------------------------------------------------------ reading
def _kind_name(t: type) -> str:
    return {str: "a string", int: "an integer", float: "a number", bool: "true or false", list: "a list",
            dict: "a table"}[t]


def _check_type(where: str, key: str, value: Any, want: type) -> None:
    ok = isinstance(value, want) and not (want in (int, float) and isinstance(value, bool))
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        ok = True
    if not ok:
        raise SweepError(f"{where}: {key} must be {_kind_name(want)}, got {value!r}")


_PARAMS = ENV_FIELDS + TRAIN_FIELDS


def _check_keys(where: str, table: dict, allowed: dict[str, type], fields_too: tuple[str, ...] = (),
                fields_what: str = "") -> None:
    """Keys of a table are `allowed` (with their types) or one of `fields_too` (config fields)."""
    for key, value in table.items():
        if key in allowed:
            _check_type(where, key, value, allowed[key])
        elif key not in fields_too:
            known = sorted(allowed) + ([fields_what] if fields_what else [])
            raise SweepError(f"{where}: unknown key {key!r}{did_you_mean(key, [*allowed, *fields_too])}; "
                             f"allowed: {', '.join(known)}")


def _check_train_types(where: str, table: dict) -> None:
    """TrainConfig fields of a table have the field's type (checked here so the error names the table)."""
    for key, value in table.items():
        if key in FIELD_KINDS and not (key == "eps" and value is None):
            _check_type(where, key, value, FIELD_KINDS[key])


def _check_param(where: str, key: str) -> None:
    if key in ("seed", "seeds"):
        raise SweepError(f"{where}: {key!r} cannot be swept: a run's seeds are one population, set them in "
                         "[budget.NAME] (seeds = S, seed = first seed)")
    if key not in _PARAMS:
        raise SweepError(f"{where}: unknown key {key!r}{did_you_mean(key, _PARAMS)}: not a RelayConfig field nor "
                         "a TrainConfig field (`tirelay config fields` lists them)")


def _grid(where: str, table: dict) -> dict[str, list]:
    for key, values in table.items():
        _check_param(where, key)
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: {key} must be a non-empty list of values to sweep, got {values!r} "
                             f"(write [{values!r}] for one value, or set it in [env]/[train])")
        for v in values:
            _check_train_types(where, {key: v})
    return dict(table)


def load_sweep_file(path: Path) -> dict:
    data = read_toml(path, "sweep file", SweepError)
    for key, value in data.items():
        if key not in _TOP:
            raise SweepError(f"{path}: unknown table [{key}]; allowed: {', '.join(f'[{k}]' for k in _TOP)}")
        if not isinstance(value, _TOP[key]):
            what = "an array of tables [[run]]" if key == "run" else f"a table [{key}]"
            raise SweepError(f"{path}: {key} must be {what}, got {value!r}")
    return data


def _budgets(path: Path, data: dict) -> dict[str, dict]:
    budgets = data.get("budget", {})
    for name, b in budgets.items():
        where = f"{path} [budget.{name}]"
        if not isinstance(b, dict):
            raise SweepError(f"{where} must be a table, got {b!r}")
        _check_keys(where, b, _BUDGET_KEYS, TRAIN_FIELDS, "any TrainConfig field")
        _check_train_types(where, b)
        for need in ("steps", "seeds"):
            if need not in b:
                raise SweepError(f"{where}: missing {need!r} (every budget states its step budget and seeds)")
        if "grid" in b:
            _grid(f"{where[:-1]}.grid]", b["grid"])
    return budgets


def choose_budget(path: Path, data: dict, budget: str | None) -> str | None:
    names = list(data.get("budget", {}))
    if budget is None:
        if not names:
            return None
        if len(names) == 1:
            return names[0]
        if "quick" in names:
            return "quick"
        raise SweepError(f"{path} defines budgets {names}: choose one with --budget")
    if budget not in names:
        raise SweepError(f"{path} has no budget {budget!r}; its budgets: {names or 'none'}")
    return budget


# ------------------------------------------------------------------ planning
def plan_sweep(path: str | Path, budget: str | None = None) -> SweepPlan:
    """Read and validate a sweep file; every run resolved."""
    path = Path(path)
    data = load_sweep_file(path)
    meta = data.get("sweep", {})
    _check_keys(f"{path} [sweep]", meta, _SWEEP_KEYS)
    env_base, train_base = data.get("env", {}), data.get("train", {})
    _check_base(path, env_base, train_base)
    budgets = _budgets(path, data)
    bname = choose_budget(path, data, budget)
    b = dict(budgets.get(bname, {})) if bname else {}
    budget_grid, b_episodes, b_desc = b.pop("grid", {}), b.pop("episodes", None), b.pop("description", "")
    grid = {**_grid(f"{path} [grid]", data.get("grid", {})), **budget_grid}
    blocks = data.get("run", [{}]) or [{}]
    _check_run_blocks(path, blocks)
    evaluate = _evaluate_table(path, data.get("evaluate", {}), b_episodes)

    runs: list[RunPlan] = []
    combos = [dict(zip(grid, vals)) for vals in itertools.product(*grid.values())] if grid else [{}]
    for combo in combos:  # grid-major: a partial sweep covers every method at the first settings
        for i, blk in enumerate(blocks):
            run_params = {k: v for k, v in blk.items() if k not in _RUN_KEYS}
            params = {**run_params, **combo}
            name_part = blk.get("name") or ",".join(f"{k}={format_value(v)}" for k, v in run_params.items())
            grid_part = ",".join(f"{k}={format_value(v)}" for k, v in combo.items())
            name = ",".join(x for x in (name_part, grid_part) if x) or "base"
            algo = params.get("algo", train_base.get("algo", TrainConfig.algo))
            label = blk.get("label") or pretty({"algo": algo, **{k: v for k, v in params.items()
                                                               if k in TRAIN_FIELDS}})
            runs.append(_resolve_run(path, f"[[run]] #{i + 1}", name, label, params, env_base, train_base, b,
                                     evaluate))
    _check_names(path, runs)
    paper = data.get("paper", {})
    _check_paper(path, paper, runs)
    return SweepPlan(meta.get("name", path.stem), bname or "default", str(path.resolve()), runs,
                     meta.get("description", ""), list(meta.get("figures", [])), evaluate, paper, b_desc)


def _check_base(path: Path, env_base: dict, train_base: dict) -> None:
    for table, mine, other, mine_name, other_name in (("env", ENV_FIELDS, TRAIN_FIELDS, "RelayConfig", "train"),
                                                      ("train", TRAIN_FIELDS, ENV_FIELDS, "TrainConfig", "env")):
        for key in (env_base if table == "env" else train_base):
            if key not in mine:
                hint = f" (it belongs in [{other_name}])" if key in other else ""
                hint = hint or did_you_mean(key, mine)
                raise SweepError(f"{path} [{table}]: unknown key {key!r}: not a {mine_name} field{hint}; "
                                 "`tirelay config fields` lists them")
    _check_train_types(f"{path} [train]", train_base)
    try:
        RelayConfig.from_dict(env_base)
    except ValueError as e:
        raise SweepError(f"{path} [env]: {e}") from None


def _check_run_blocks(path: Path, blocks: list) -> None:
    for i, blk in enumerate(blocks):
        where = f"{path} [[run]] #{i + 1}"
        if not isinstance(blk, dict):
            raise SweepError(f"{where} must be a table, got {blk!r}")
        _check_keys(where, blk, _RUN_KEYS, _PARAMS, "any RelayConfig or TrainConfig field")
        for key in blk:
            if key not in _RUN_KEYS:
                _check_param(where, key)
        _check_train_types(where, blk)


def _check_paper(path: Path, paper: dict, runs: list[RunPlan]) -> None:
    _check_keys(f"{path} [paper]", paper, _PAPER_KEYS)
    labels = {r.label for r in runs}
    for table in ("average_reward", "decay_onset"):
        for key, value in paper.get(table, {}).items():
            if key not in labels:
                raise SweepError(f"{path} [paper.{table}]: unknown key {key!r}: keys are run labels "
                                 f"({', '.join(sorted(labels))})")
            _check_type(f"{path} [paper.{table}]", key, value, float)


def _evaluate_table(path: Path, table: dict, budget_episodes: int | None) -> dict[str, Any]:
    where = f"{path} [evaluate]"
    _check_keys(where, table, _EVAL_KEYS)
    at = table.get("at", {})
    for key, values in at.items():
        if key not in ENV_FIELDS:
            raise SweepError(f"{path} [evaluate.at]: unknown key {key!r}: evaluation settings are RelayConfig "
                             f"fields ({', '.join(ENV_FIELDS)})")
        if not isinstance(values, list) or not values:
            raise SweepError(f"{path} [evaluate.at]: {key} must be a non-empty list of values, got {values!r}")
    episodes = budget_episodes if budget_episodes is not None else table.get("episodes", DEFAULT_EPISODES)
    if episodes < 1:
        raise SweepError(f"{where}: episodes must be >= 1, got {episodes}")
    out = {"episodes": episodes, "deterministic": table.get("deterministic", True),
           "seed": table.get("seed", EVAL_SEED), "at": at}
    builtin = table.get("builtin", [])
    for name in builtin:
        if name not in POLICIES:
            raise SweepError(f"{where}: builtin names built-in policies ({', '.join(POLICIES)}), got {name!r}"
                             f"{did_you_mean(str(name), POLICIES)}")
    if builtin:  # absent otherwise, so plans made before the key existed still match
        out["builtin"] = list(builtin)
    return out


def _resolve_run(path: Path, where: str, name: str, label: str, params: dict, env_base: dict,
                 train_base: dict, budget: dict, evaluate: dict) -> RunPlan:
    env_d = {**env_base, **{k: v for k, v in params.items() if k in ENV_FIELDS}}
    train_d = {**train_base, **budget, **{k: v for k, v in params.items() if k in TRAIN_FIELDS}}
    where = f"{path} run {name!r} ({where})"
    try:
        env = RelayConfig.from_dict(env_d)
    except ValueError as e:
        raise SweepError(f"{where}: {e}") from None
    try:
        tc = TrainConfig.from_dict(train_d)
    except (TypeError, ValueError) as e:
        raise SweepError(f"{where}: {e}") from None
    if evaluate["seed"] in range(tc.seed, tc.seed + tc.seeds):
        raise SweepError(f"{path} [evaluate]: seed {evaluate['seed']} is a training seed of run {name!r} "
                         f"({tc.seed_list}): evaluate on fresh worlds")
    for key, values in evaluate["at"].items():
        for v in values:
            try:
                other = RelayConfig.from_dict({**env.to_dict(), key: v})
            except ValueError as e:
                raise SweepError(f"{path} [evaluate.at]: {key} = {v!r}: {e}") from None
            if (other.n_uavs, other.obs_dim) != (env.n_uavs, env.obs_dim):
                raise SweepError(f"{path} [evaluate.at]: {key} = {v!r} changes the policy's input (n_uavs "
                                 f"{env.n_uavs} -> {other.n_uavs}, obs_dim {env.obs_dim} -> {other.obs_dim}); "
                                 "a trained policy can only be evaluated where its observation has the same size")
    return RunPlan(name, label, params, env.to_dict(), tc.to_dict())


def _check_names(path: Path, runs: list[RunPlan]) -> None:
    seen: dict[str, int] = {}
    for r in runs:
        if not _NAME_OK.match(r.name) or r.name in RESERVED_NAMES:
            raise SweepError(f"{path}: run name {r.name!r} is not a usable folder name (letters, digits and "
                             f"_ . = , + - [ ] only; not {', '.join(RESERVED_NAMES)}); give the run a name = ...")
        seen[r.name] = seen.get(r.name, 0) + 1
    dup = [n for n, c in seen.items() if c > 1]
    if dup:
        raise SweepError(f"{path}: runs {dup} appear more than once (two [[run]] entries with the same values?)")
