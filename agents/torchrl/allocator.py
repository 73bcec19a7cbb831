"""Keep freed tensor memory in the process: glibc's malloc otherwise hands it back and faults it in again.

PyTorch's CPU tensors come from ``malloc``. glibc serves blocks above its mmap threshold with a
fresh ``mmap`` and unmaps them on ``free``, and it trims the top of its heap as it empties, so the
PPO update's megabyte-sized temporaries (a shuffled 1536 x 1149 critic batch is 7 MB) are faulted
in page by page on every allocation. On this project's 2-core VM that made a row gather take
1.3 ms instead of 0.15. Raising the mmap and trim thresholds (``mallopt``, the same settings as the
``MALLOC_MMAP_THRESHOLD_`` and ``MALLOC_TRIM_THRESHOLD_`` variables, which take effect only at
process start) keeps those pages for reuse; resident memory then stays at its peak. jemalloc or
tcmalloc through ``LD_PRELOAD`` do the same, but need system packages and a launcher.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import platform

logger = logging.getLogger(__name__)

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 << 20  # glibc's upper limit on 64-bit systems: larger blocks are still mapped
TRIM_THRESHOLD = 1 << 30


@functools.cache
def keep_freed_memory() -> bool:
    """Set the thresholds once per process; False where the C library is not glibc (nothing changes)."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    done = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1 and libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    if not done:
        logger.warning("mallopt refused the mmap/trim thresholds; freed memory goes back to the system")
    return done
