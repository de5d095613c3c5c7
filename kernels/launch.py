"""Kernels bound once to an env's buffers, launched without Taichi's per-call argument handling.

A Taichi kernel call re-derives everything about its arguments on every launch in Python: the
template key, each torch tensor's contiguity, device, gradient and data pointer, a fresh launch
context. For the step that is ~50 of the ~55 µs a one-world launch takes on the 2-core VM
(`python docs/benchmarks/launch_cost.py`). An env's buffers never move (`load_state_dict`
copies into them), so `bind` does that work once: it compiles through the ordinary call path, keeps
the compiled kernel and a launch context with the buffers' pointers, and each launch is one call
into Taichi's runtime (3-4 µs). Same kernel, same arguments, so the results are the same bit for bit
(tests/test_kernel_launch.py).

This reads Taichi's internals (`Kernel.compiled_kernels`, `Program.launch_kernel`, 1.7.x): where they
are missing, `bind` falls back to the ordinary call, which is only slower. CPU buffers only: on CUDA
the ordinary call stays (untested here, and a GPU launch is not bound by Python the same way).
"""

from __future__ import annotations

from typing import Callable

import torch


def _ordinary(kernel, args: tuple) -> Callable[[], None]:
    return lambda: kernel(*args)


def bind(kernel, *args) -> Callable[[], None]:
    """`launch()` runs `kernel(*args)`. args: torch tensors that keep their storage for the binding's
    life (the env's buffers), then compile-time template values (the serial flag)."""
    n = next((k for k, a in enumerate(args) if not isinstance(a, torch.Tensor)), len(args))
    tensors = list(args[:n])
    if any(isinstance(a, torch.Tensor) for a in args[n:]) or any(
            not t.is_contiguous() or t.requires_grad or t.device.type != "cpu" for t in tensors):
        return _ordinary(kernel, args)  # CUDA launches keep Taichi's own path (its launcher rewrites contexts)
    try:
        from taichi.lang import impl

        primal = kernel._primal
        key = primal.ensure_compiled(*args)
        compiled = primal.compiled_kernels[key]
        prog = impl.get_runtime().prog
        data = prog.compile_kernel(prog.config(), prog.get_device_caps(), compiled)
        ctx = compiled.make_launch_context()
        for slot, t in enumerate(tensors):
            ctx.set_arg_external_array_with_shape((slot,), int(t.data_ptr()), t.element_size() * t.nelement(),
                                                  tuple(t.shape), 0)
        launch = prog.launch_kernel
    except (AttributeError, KeyError, TypeError):  # another Taichi: the ordinary call still works
        return _ordinary(kernel, args)

    def run() -> None:
        launch(data, ctx)

    run.tensors = tensors  # the binding keeps its buffers alive
    return run

