"""Freed tensor memory stays in the process (tirelay.train.allocator): rounds of large tensors
stop faulting their pages in again."""

import os
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(sys.platform != "linux" or platform.libc_ver()[0] != "glibc",
                                reason="glibc's malloc settings")

ROUNDS = """
import resource, torch
from tirelay.train.allocator import keep_freed_memory
print(keep_freed_memory())
def round_(k):  # ten activations alive together, then freed, each round a little larger (1.5 MB + 48 KB x k)
    xs = [torch.ones(3, 2048 + 64 * k, 64) for _ in range(10)]
    del xs
round_(0)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for k in range(1, 21):
    round_(k)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(keep: str) -> tuple[bool, int]:
    env = {**os.environ, "TIRELAY_KEEP_FREED_MEMORY": keep}
    out = subprocess.run([sys.executable, "-c", ROUNDS], capture_output=True, text=True, check=True,
                         env=env).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.slow
def test_kept_memory_spares_the_page_faults_of_repeated_tensors():
    tuned, with_keep = faults("1")
    untouched, without = faults("0")
    assert tuned and not untouched
    # glibc's defaults map each round's tensors afresh (20 rounds x ~4,000 pages); kept, only the growth faults
    assert without > 50_000
    assert with_keep < without / 10
