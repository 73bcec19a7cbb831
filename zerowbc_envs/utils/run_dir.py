"""A training run's folder: who may write it, what is left over from a kill, and whether it holds a run.

- :class:`RunLock`: ``run.lock`` holds the PID and host of the trainer writing the folder, under an
  exclusive ``flock``. The kernel drops the lock when the process dies (even by SIGKILL), so a stale
  file never blocks; a live holder is named in the error.
- :func:`clean_temporary_files`: atomic writes stage ``.<stem>.<random>.tmp<suffix>`` files beside
  their target; a kill between staging and rename leaves them behind, so a new start removes them.
- :func:`check_new_run`: a folder that already holds a checkpoint is refused unless the run is
  resumed, warm-started or ``force``-d (which removes the old run's files first).
- :class:`DeferredInterrupt`: Ctrl-C ends a training loop between steps, so its checkpoint is exact.

Shared by every trainer (tracker, tokenizer, evaluator, generator).
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import shutil
import signal
import socket
import threading
import time
from pathlib import Path

logger = logging.getLogger(__name__)

LOCK_NAME = "run.lock"
# Files of a tracker run that --force replaces (other trainers pass their own).
RUN_FILES = ("checkpoint.pt", "policy.pt", "history.json", "tensorboard")


class RunFolderError(ValueError):
    """A run folder that this command may not use as asked."""


class RunLock:
    """Exclusive ownership of a run folder while training (``with RunLock(folder): ...``)."""

    def __init__(self, folder: str | os.PathLike) -> None:
        self.path = Path(folder) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise RunFolderError(f"{self.path.parent} is being trained by another process ({holder}); wait for it, "
                                 f"stop it, or pick another --out-dir") from None
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                 "since": time.strftime("%Y-%m-%dT%H:%M:%S")}).encode())
        os.fsync(fd)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        info = json.loads(os.read(fd, 4096).decode() or "{}")
        return f"pid {info.get('pid', '?')} on {info.get('host', '?')} since {info.get('since', '?')}"
    except (OSError, ValueError):
        return "unknown process"


def clean_temporary_files(folder: str | os.PathLike) -> list[Path]:
    """Remove the staging files that a killed atomic write left in ``folder``; returns them."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for path in folder.glob(".*.tmp*"):
        if path.is_file():
            path.unlink()
            removed.append(path)
    return removed


def check_new_run(folder: str | os.PathLike, checkpoint_name: str, *, resume: bool, init_from: str | None,
                  force: bool, run_files: tuple[str, ...] = RUN_FILES) -> None:
    """Refuse to start a fresh run over an existing one unless asked to; ``force`` clears it first."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"--out-dir {folder} is a file; pass a folder")
    existing = folder / checkpoint_name
    if resume:
        if not existing.is_file():
            raise RunFolderError(f"no checkpoint at {existing}; start without --resume or point --out-dir at a run")
        return
    if not existing.is_file() or init_from:
        return
    if not force:
        raise RunFolderError(f"{folder} already holds a run ({existing.name}); pass --resume to continue it, "
                             f"--force to replace it, or another --out-dir")
    for name in run_files:
        path = folder / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


class DeferredInterrupt:
    """Ctrl-C during training finishes the current iteration, then checkpoints (a second one aborts).

    An interrupt in the middle of an update would leave the model between iterations, which no
    checkpoint could resume exactly. The trainer polls ``requested`` between iterations.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        logger.warning("interrupt: finishing this iteration and writing a checkpoint (Ctrl-C again aborts)")

    def restore(self) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None
