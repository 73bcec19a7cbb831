"""keep_freed_memory: freed tensor memory is reused, not handed back to the system and faulted in again."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

PROGRAM = """
import resource, sys, torch
from agents.torchrl.allocator import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
def faults():
    start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for mib in range(8, 24):  # temporaries of 8 to 23 MiB, each larger than the last
        torch.ones(mib << 18).sum()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start
faults()
print(faults())
"""


def _second_round_faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", PROGRAM, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt thresholds are glibc's")
def test_freed_tensor_memory_is_reused_without_page_faults():
    kept = _second_round_faults("keep")
    default = _second_round_faults("default")
    assert kept < 100  # pages of the first round are reused
    assert default > 10 * max(kept, 100)  # glibc's defaults unmap and fault in again (the premise)
