"""One Taichi runtime per process: initialised on first use, with the offline cache on."""

from __future__ import annotations

import contextlib
import io
import os

os.environ.setdefault("TI_LOG_LEVEL", "warn")
with contextlib.redirect_stdout(io.StringIO()):  # Taichi prints a banner on import
    import taichi as ti

_ARCH: str | None = None


def ensure_taichi(arch: str = "cpu"):
    """Initialise Taichi once (quietly) and return the module. `arch` is "cpu" or "cuda".

    Taichi has a single global runtime, so every env in a process shares one arch.
    """
    global _ARCH
    if arch not in ("cpu", "cuda"):
        raise ValueError(f"arch must be 'cpu' or 'cuda', got {arch!r}")
    if _ARCH is not None:
        if arch != _ARCH:
            raise RuntimeError(f"Taichi is already running on arch={_ARCH!r} in this process; "
                               f"cannot start another env on arch={arch!r}")
        return ti
    cache = os.environ.get("TIRELAY_TI_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "tirelay", "taichi"))
    threads = os.environ.get("TIRELAY_THREADS")
    kwargs = {}
    if threads:
        kwargs["cpu_max_num_threads"] = int(threads)
    with contextlib.redirect_stdout(io.StringIO()):
        ti.init(
            arch=ti.cpu if arch == "cpu" else ti.cuda,
            default_fp=ti.f64,  # every intermediate in float64; stored values are cast to f32
            default_ip=ti.i32,
            fast_math=False,  # same results as the NumPy reference, to the last bit where possible
            offline_cache=True,
            offline_cache_file_path=cache,
            check_out_of_bound=False,
            **kwargs,
        )
    _ARCH = arch
    return ti
