"""How sweep runs and settings are named and labelled: `format_value` writes a config value
into a run folder name (`eps=0.9`, `n_nfz=1-13`), `pretty` a label for figures and tables."""

from __future__ import annotations

from typing import Any

def format_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v).rstrip("0").rstrip(".") if "e" not in repr(v) else repr(v)
    if isinstance(v, (list, tuple)):
        return "-".join(format_value(x) for x in v)
    return str(v)


_PRETTY_ALGO = {"mixgreedy": "Mix-Greedy MAPPO", "mappo": "MAPPO", "masac": "MASAC", "maddpg": "MADDPG"}
_PRETTY_KEY = {"eps": "ε", "eps_decay": "ε_decay", "eps_min": "ε_min", "n_nfz": "NFZs", "n_uavs": "UAVs",
               "n_ground": "GPs"}


def pretty(params: dict[str, Any]) -> str:
    """A human label: {'algo': 'mixgreedy', 'eps': 0.9} -> 'Mix-Greedy MAPPO (ε=0.9)'."""
    head = _PRETTY_ALGO.get(params.get("algo"), params.get("algo", ""))
    rest = ", ".join(f"{_PRETTY_KEY.get(k, k)}={format_value(v)}" for k, v in params.items() if k != "algo")
    if head and rest:
        return f"{head} ({rest})"
    return head or rest or "base"
