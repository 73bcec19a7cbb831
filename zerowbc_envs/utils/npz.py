"""Reading ``.npz`` archives with every array's size checked from its header before any data is read.

``np.load`` on an ``.npz`` is lazy, but ``data[key]`` allocates whatever the member's header
declares: a 200-byte file can ask for terabytes. :func:`load_npz` reads each member's ``.npy``
header first and refuses the archive when an array (or all of them) would exceed ``max_bytes``.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import BinaryIO

import numpy as np

# Ample for any motion file: 10 minutes at 1 kHz of 40 bodies' poses and velocities is ~1.2 GB.
MAX_NPZ_BYTES = 2 << 30


class NpzSizeError(ValueError):
    """An archive whose arrays declare more memory than allowed."""


def read_npy_header(handle: BinaryIO) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of the ``.npy`` stream at ``handle``, read without its data (ValueError if unknown)."""
    version = np.lib.format.read_magic(handle)
    readers = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
    if version not in readers:
        raise ValueError(f"unsupported .npy format version {version}")
    shape, _, dtype = readers[version](handle)
    return tuple(int(n) for n in shape), np.dtype(dtype)


def declared_arrays(path: str | os.PathLike) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{name: (shape, dtype)}`` of every ``.npy`` member, from the headers alone."""
    out = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            if info.filename.endswith(".npy"):
                with archive.open(info) as handle:
                    out[info.filename[: -len(".npy")]] = read_npy_header(handle)
    return out


def load_npz(path: str | os.PathLike, max_bytes: int = MAX_NPZ_BYTES) -> dict[str, np.ndarray]:
    """Every array of the archive at ``path`` (no pickled objects), after the size check."""
    path = Path(path)
    try:
        declared = declared_arrays(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as error:
        raise ValueError(f"not a readable .npz archive ({error})") from None
    sizes = {key: int(np.prod(shape, dtype=np.float64)) * dtype.itemsize for key, (shape, dtype) in declared.items()}
    if sum(sizes.values()) > max_bytes:
        key = max(sizes, key=sizes.get)
        shape, dtype = declared[key]
        raise NpzSizeError(f"field {key!r} declares shape {shape} of {dtype} ({sizes[key] / 2**30:.1f} GiB; all "
                           f"fields {sum(sizes.values()) / 2**30:.1f} GiB), over the {max_bytes / 2**30:.1f} GiB "
                           f"limit (raise it with max_bytes=)")
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}
