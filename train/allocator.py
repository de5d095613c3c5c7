"""Keep freed tensor memory in the process for the next tensor (glibc's malloc settings).

By default glibc maps every allocation of 128 KB or more (a threshold that only adapts
upward) straight from the kernel and unmaps it when freed, so the next tensor of that size
faults its pages in again, zero-filled by the kernel, 4 KB at a time. A PPO update allocates
and frees hundreds of 0.1-3 MB activations and gradients per minibatch: a 15-second `tirelay
bench train` took 1.2-2.0 million minor page faults that way, 95 thousand with the settings
below (docs/engineering.md, "Memory allocation"). Linux with glibc only; elsewhere nothing changes.
`TIRELAY_KEEP_FREED_MEMORY=0` in the environment leaves glibc's defaults (to compare, or where
the process's resident memory matters more than speed).
"""

from __future__ import annotations

import ctypes
import os
import platform
import sys

# mallopt(3) parameters (glibc malloc.h)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
MMAP_THRESHOLD_BYTES = 32 << 20  # glibc's largest on 64-bit: only blocks over 32 MB get their own mapping
TRIM_THRESHOLD_BYTES = 1 << 30  # give freed heap back to the kernel only past 1 GB unused
TOP_PAD_BYTES = 256 << 20  # grow the heap 256 MB at a time (untouched pages cost no memory)

_tuned: bool | None = None


def keep_freed_memory() -> bool:
    """Apply the settings above once per process; True where they are in force."""
    global _tuned
    if _tuned is None:
        _tuned = False
        wanted = os.environ.get("TIRELAY_KEEP_FREED_MEMORY", "1") != "0"
        if wanted and sys.platform == "linux" and platform.libc_ver()[0] == "glibc":
            try:
                mallopt = ctypes.CDLL(None).mallopt
            except (OSError, AttributeError):
                return False
            mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
            _tuned = all(mallopt(param, value) == 1 for param, value in (
                (M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES), (M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
                (M_TOP_PAD, TOP_PAD_BYTES)))
    return _tuned
