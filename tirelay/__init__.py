"""tirelay: massively parallel multi-UAV air-ground relay simulation and learners."""

from tirelay.config import RelayConfig
from tirelay.types import TERM_NAMES, StepResult

__version__ = "0.1.0"


def __getattr__(name):
    # RelayEnv pulls in Taichi; import it only when asked for.
    if name == "RelayEnv":
        from tirelay.env import RelayEnv

        return RelayEnv
    raise AttributeError(f"module 'tirelay' has no attribute {name!r}")


__all__ = ["RelayConfig", "RelayEnv", "StepResult", "TERM_NAMES"]
