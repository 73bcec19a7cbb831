"""numba's on-disk cache, kept in a folder named by the source of this package.

numba drops a cached function only when its own file changes. The step kernel (kernel.py) calls the
reward terms of rewards.py, the observation writers and the rotation helpers, so an edited reward term
would otherwise run as the stale machine code the kernel was cached with, silently. Keying the folder
by every source file of the package recompiles after any edit (about half a minute) and never runs
stale code. An explicit ``NUMBA_CACHE_DIR`` still wins.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numba

PACKAGE = Path(__file__).resolve().parents[1]
KEEP = 3  # cache folders of recent source versions kept; older ones are removed


def source_digest(package: Path = PACKAGE) -> str:
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def configure() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "zerowbc" / "numba"
    folder = root / source_digest()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)  # most recently used first when pruning
        for old in sorted((p for p in root.iterdir() if p.is_dir() and p != folder),
                          key=lambda p: p.stat().st_mtime, reverse=True)[KEEP - 1:]:
            shutil.rmtree(old, ignore_errors=True)
    except OSError:  # no writable home: numba's default (__pycache__ beside the sources) is used
        return
    numba.config.CACHE_DIR = str(folder)


configure()
