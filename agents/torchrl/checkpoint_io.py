"""Reading and writing tracker checkpoints without ever running code from a file.

Checkpoints are ``torch.save`` pickles. They are read with ``torch.load(weights_only=True)``:
torch's restricted unpickler builds only tensors, containers and plain Python values, plus the
few numpy globals on :data:`NUMPY_SAFE_GLOBALS` (the curriculum state keeps numpy arrays). A file
that names any other global (a pickle payload, or a checkpoint of another project) is refused
with :class:`CheckpointError` before anything in it runs.
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from zerowbc_envs.utils.atomic import atomic_path

# What numpy arrays and scalars pickle into; nothing here can call arbitrary code: _reconstruct
# only builds an ndarray subtype that must itself be allowlisted.
NUMPY_SAFE_GLOBALS: tuple[Any, ...] = (
    np._core.multiarray._reconstruct, np._core.multiarray.scalar, np.ndarray, np.dtype,
    *(type(np.dtype(code)) for code in "?bBhHiIlLqQefdgFDG"),
)


class CheckpointError(ValueError):
    """A file that is not a readable, safe ZeroWBC checkpoint."""


def load_checkpoint(path: str | os.PathLike, expected_format: str | None = None) -> dict[str, Any]:
    """The dict stored at ``path``, loaded with torch's weights-only unpickler onto the CPU.

    Raises :class:`FileNotFoundError` for a missing file and :class:`CheckpointError` for a file
    that is corrupt, not a dict, of another ``format``, or that would need unsafe globals.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        with torch.serialization.safe_globals(list(NUMPY_SAFE_GLOBALS)):
            state = torch.load(path, weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointError(f"{path}: refused to load: the file needs objects that a weights-only load does "
                              f"not build ({first}); only tensors, numbers, strings and numpy arrays are "
                              f"read, so a pickle payload never runs") from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile, AttributeError, TypeError) as error:
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(error).__name__}: "
                              f"{str(error).strip().splitlines()[0] if str(error).strip() else ''})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: a checkpoint holds a dict, found {type(state).__name__}")
    if expected_format is not None and state.get("format") != expected_format:
        raise CheckpointError(f"{path} is not a ZeroWBC tracker checkpoint (format {state.get('format')!r}, "
                              f"expected {expected_format!r})")
    return state


def save_checkpoint(obj: dict[str, Any], path: str | os.PathLike) -> None:
    """``torch.save`` to a temporary file beside ``path``, then rename it into place."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
