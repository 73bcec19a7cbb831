"""Shared by the readers: errors naming the file, file checks, ``.npz`` reading without unpickling,
and building the motion."""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from generation.smpl.motion import SMPLFormatError, SMPLMotion

_PICKLED = object()  # marks an npz field that holds a pickled object (never unpickled)


def _fail(path: Path, message: str) -> SMPLFormatError:
    return SMPLFormatError(f"{path}: {message}")


def _existing(path: str | os.PathLike, what: str = "motion file") -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    return path


def _read_npz(path: Path) -> dict[str, Any]:
    """Every field of an ``.npz``; fields holding pickled objects map to ``_PICKLED``."""
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise _fail(path, f"not a readable .npz file ({error})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise _fail(path, "a single .npy array, not an .npz archive of named arrays")
    arrays: dict[str, Any] = {}
    with data:
        for key in data.files:
            try:
                arrays[key] = data[key]
            except ValueError as error:
                if "allow_pickle" not in str(error):
                    raise _fail(path, f"field {key!r} is unreadable ({error})") from None
                arrays[key] = _PICKLED
            except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as error:
                raise _fail(path, f"not a readable .npz file: field {key!r} is corrupted ({error})") from None
    return arrays


def _build(path: Path, fmt: str, **fields: Any) -> SMPLMotion:
    # Named by the full path while it is checked, so any error names the file; then by its stem.
    motion = SMPLMotion(name=str(path), source=f"{fmt}:{path}", **fields)
    motion.name = path.stem
    return motion
