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

# Gymnasium registration of "tirelay/Relay-v0" (cheap: no Taichi until an env is made).
try:
    from gymnasium.envs.registration import register as _register
    from gymnasium.envs.registration import registry as _registry
except ImportError:  # pragma: no cover - gymnasium is a dependency; stay importable without it
    pass
else:
    if "tirelay/Relay-v0" not in _registry:
        _register(id="tirelay/Relay-v0", entry_point="tirelay.gym_env:RelayGymEnv",
                  vector_entry_point="tirelay.gym_env:RelayVectorEnv")
    del _register, _registry
