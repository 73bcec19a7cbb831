"""Checked, typed access to the fields of a read ``.npz``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from generation.smpl.formats.common import _PICKLED, _fail
from generation.smpl.motion import SMPLFormatError
from zerowbc_envs.utils.arrays import checked_array

GENDERS: tuple[str, ...] = ("neutral", "male", "female")


def _field(arrays: Mapping[str, Any], key: str, path: Path) -> Any:
    value = arrays[key]
    if value is _PICKLED:
        raise _fail(path, f"field {key!r} holds a pickled Python object; only plain arrays are read")
    return value


def _require(arrays: Mapping[str, Any], keys: tuple[str, ...], path: Path, what: str) -> None:
    missing = [key for key in keys if key not in arrays]
    if missing:
        raise _fail(path, f"missing fields {missing} of a {what} file (found {sorted(arrays)})")


def _shaped(arrays: Mapping[str, Any], key: str, spec: tuple[int | str, ...], path: Path,
            dims: dict[str, int]) -> np.ndarray:
    """Field ``key`` as a finite float array of shape ``spec``; named dims ("N") agree across fields."""
    return checked_array(_field(arrays, key, path), spec, str(path), key, dims, SMPLFormatError)


def _width(arrays: Mapping[str, Any], key: str, widths: tuple[int, ...], path: Path,
           dims: dict[str, int]) -> np.ndarray:
    """A (N, W) field whose width W is one of ``widths``."""
    array = np.asarray(_field(arrays, key, path))
    if array.ndim != 2 or array.shape[1] not in widths:
        raise _fail(path, f"field {key!r} has shape {array.shape}, expected (N, W) with W in {list(widths)}")
    return _shaped(arrays, key, ("N", array.shape[1]), path, dims)


def _scalar(arrays: Mapping[str, Any], key: str, path: Path) -> float:
    array = np.asarray(_field(arrays, key, path)).reshape(-1)
    if array.size != 1 or not np.issubdtype(array.dtype, np.number):
        raise _fail(path, f"field {key!r} must be one number (shape () or (1,)), got {np.asarray(arrays[key])!r}")
    return float(array[0])


def _rate(value: float, path: Path, key: str) -> float:
    if not np.isfinite(value) or value <= 0:
        raise _fail(path, f"field {key!r} must be a positive frame rate, got {value}")
    return float(value)


def _string(arrays: Mapping[str, Any], key: str, path: Path, default: str = "") -> str:
    if key not in arrays:
        return default
    array = np.asarray(_field(arrays, key, path))
    if array.size != 1 or array.dtype.kind not in "US":
        raise _fail(path, f"field {key!r} must be one string (shape () or (1,)), got {array!r}")
    item = array.reshape(-1)[0]
    return item.decode("utf-8") if isinstance(item, bytes) else str(item)


def _strings(arrays: Mapping[str, Any], key: str, path: Path) -> list[str]:
    if key not in arrays:
        return []
    array = np.asarray(_field(arrays, key, path))
    if array.ndim != 1 or (array.size and array.dtype.kind not in "US"):
        raise _fail(path, f"field {key!r} must be a 1-d array of strings, got shape {array.shape} dtype {array.dtype}")
    return [item.decode("utf-8") if isinstance(item, bytes) else str(item) for item in array.tolist()]


def _gender(arrays: Mapping[str, Any], path: Path) -> str:
    gender = _string(arrays, "gender", path, "neutral").strip().lower()
    if gender not in GENDERS:
        raise _fail(path, f"field 'gender' is {gender!r}, expected one of {list(GENDERS)}")
    return gender


def _frames(dims: dict[str, int], path: Path) -> None:
    if dims.get("N", 0) < 2:
        raise _fail(path, f"a motion needs at least 2 frames, found N={dims.get('N', 0)}")
