"""Taichi kernels of the relay world (`tirelay.kernels`).

The physics knows no learner: kernels take flat float32/int32/uint8 buffers (torch tensors
or numpy arrays, passed zero-copy as Taichi ndarrays) and a parameter block built by
`Layout`. `tirelay.env.RelayEnv` owns the buffers and gives them names.
"""

from tirelay.kernels.layout import Layout
from tirelay.kernels.runtime import ensure_taichi

__all__ = ["Layout", "ensure_taichi"]
