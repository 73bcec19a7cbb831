"""Human motion given as named joint positions, read into a :class:`JointMotion` (22 SMPL joints, Z-up, metres).

Fields (every container holds the same ones):

- ``positions`` (T, J, 3): T >= 2 frames of J joints, finite numbers;
- ``joint_names`` (J,): distinct names, matched ignoring case, ``_ - . space`` and a namespace
  prefix (``mixamorig:Hips`` is ``Hips``);
- ``fps``: frames per second, 1-1000; ``up_axis``: "y" or "z"; ``units``: "m", "cm" or "mm";
- ``text`` (optional): what the person does.

Containers: ``.npz`` with those fields (:func:`save_joint_positions` writes one); ``.npy``
(T, J, 3) with a sidecar ``<stem>.json`` holding the other fields; ``.csv`` with a header row
``[frame,][time,]<joint>_x,<joint>_y,<joint>_z,...`` (``.x`` also), one row a frame, the other fields
in an optional sidecar ``<stem>.json``; a ``time`` column (seconds, uniform) gives the fps.
``fps``, ``up_axis`` and ``units`` come from the file; the arguments of :func:`load_joint_positions`
fill what a file lacks, and an argument that contradicts the file is an error (so is neither).

World: Z-up data is kept as it is. Y-up data is taken as right-handed and rotated by
:data:`Y_UP_TO_Z_UP` ((x, y, z) -> (z, x, y)), as SMPL's and HumanML3D's Y-up worlds are: a person
facing +z ends up facing +x. Any heading retargets; a left-handed (mirrored) file is refused.

Name maps (:data:`SKELETONS`, or a JSON file): for each of the 22 SMPL joints, one source name or a
weighted blend ``{"Spine": 0.5, "Spine1": 0.5}`` (weights sum to 1: an affine combination, e.g. to
interpolate a spine joint a skeleton lacks). Built in: ``smpl22``; ``smplh52`` (its 30 hand joints
ignored); ``mixamo`` (the BVH/Mixamo names, one joint per SMPL joint); ``xsens_mvn`` (MVN segment
origins, i.e. proximal joint centres: the SMPL pelvis, which sits ~9 cm above the hip centres, is
L5's origin jL5S1, and spine1/2/3 are L3, T12, T8). These are the anatomically nearest points, a few
cm off SMPL's joints at most, which the retargeter's per-bone scaling absorbs. Without a map the
skeleton is detected: the built-in map that finds all its names, recognizing most of the file's.

Checks raise one-line :class:`SMPLFormatError` naming the file and field: shapes and dtypes read
from the array headers before any data (T * J at most ``max_points``, default :data:`MAX_POINTS`),
finite values, distinct names, a median pelvis-to-head distance of 0.2-1.5 m once in metres (else
the message suggests ``units``), and body sides that are not mirrored.
"""

from __future__ import annotations

import csv
import itertools
import logging
import math
import os
import re
import warnings
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP, JointMotion, SMPLFormatError
from generation.smpl.name_maps import (
    MAX_SMALL_BYTES,
    SKELETONS,
    detect_skeleton,
    load_name_map,
    map_weights,
    normalize_name,
    read_json,
)
from zerowbc_envs.utils.atomic import atomic_write
from zerowbc_envs.utils.npz import read_npy_header

logger = logging.getLogger(__name__)

UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}  # metres per unit
UP_AXES: tuple[str, ...] = ("y", "z")
FPS_RANGE: tuple[float, float] = (1.0, 1000.0)
MAX_POINTS = 10_000_000  # T * J cap (240 MB as float64); raise it with max_points=
PELVIS_HEAD_RANGE: tuple[float, float] = (0.2, 1.5)  # m, median over frames: child to very tall adult
SIDECAR_KEYS: tuple[str, ...] = ("joint_names", "fps", "up_axis", "units", "text")
_FPS_RTOL = 1e-4  # file vs argument, time column vs sidecar


def _fail(path: Path | str, message: str) -> SMPLFormatError:
    return SMPLFormatError(f"{path}: {message}")


# ---------------------------------------------------------------------------- containers
def _sidecar(path: Path, required: bool) -> dict[str, Any]:
    side = path.with_suffix(".json")
    if not side.is_file():
        if required:
            raise _fail(path, f"a {path.suffix} joint array needs a sidecar {side.name} with {list(SIDECAR_KEYS)}")
        return {}
    meta = read_json(side, "sidecar")
    if not isinstance(meta, dict) or set(meta) - set(SIDECAR_KEYS):
        unknown = sorted(set(meta) - set(SIDECAR_KEYS)) if isinstance(meta, dict) else type(meta).__name__
        raise _fail(side, f"unexpected {unknown}; a sidecar is an object with keys {list(SIDECAR_KEYS)}")
    return meta


def _header(handle: BinaryIO, where: str, key: str) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype of the ``.npy`` stream at ``handle``, read without reading its data."""
    try:
        shape, dtype = read_npy_header(handle)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        raise _fail(where, f"field {key!r} is not a readable array ({error})") from None
    return shape, dtype


def _check_positions_header(shape: tuple[int, ...], dtype: np.dtype, where: str, max_points: int) -> None:
    if len(shape) != 3 or shape[2] != 3:
        raise _fail(where, f"field 'positions' has shape {shape}, expected (T, J, 3)")
    if dtype.kind not in "fiu":
        raise _fail(where, f"field 'positions' has dtype {dtype}, expected numbers")
    if shape[0] * shape[1] > max_points:
        raise _fail(where, f"field 'positions' holds {shape[0]} x {shape[1]} points, more than max_points="
                           f"{max_points}; split the motion or raise the limit")


def _read_npz(path: Path, max_points: int) -> tuple[np.ndarray, list[str], dict[str, Any]]:
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as error:
        raise _fail(path, f"not a readable .npz file ({error})") from None
    with archive:
        members = {n[:-4]: n for n in archive.namelist() if n.endswith(".npy")}
        missing = [key for key in ("positions", "joint_names") if key not in members]
        if missing:
            raise _fail(path, f"missing fields {missing} of a joint-position .npz (found {sorted(members)})")
        fields: dict[str, Any] = {}
        for key in ("positions", *SIDECAR_KEYS):
            if key not in members:
                continue
            with archive.open(members[key]) as handle:
                shape, dtype = _header(handle, str(path), key)
            if key == "positions":
                _check_positions_header(shape, dtype, str(path), max_points)
            elif dtype.hasobject:
                raise _fail(path, f"field {key!r} holds pickled Python objects; only plain arrays are read")
            elif math.prod(shape) * dtype.itemsize > MAX_SMALL_BYTES:
                raise _fail(path, f"field {key!r} has shape {shape} dtype {dtype}: over {MAX_SMALL_BYTES} bytes")
            try:
                with archive.open(members[key]) as handle:
                    fields[key] = np.lib.format.read_array(handle, allow_pickle=False)
            except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as error:
                raise _fail(path, f"field {key!r} is unreadable ({error})") from None
    meta = {key: _plain(fields[key], path, key) for key in SIDECAR_KEYS[1:] if key in fields}
    return fields["positions"], _names(fields["joint_names"], path), meta


def _plain(array: np.ndarray, path: Path, key: str) -> float | str:
    """A one-element npz field as a float or str."""
    if array.size != 1 or array.dtype.kind not in "fiuUS":
        raise _fail(path, f"field {key!r} must be one number or string, got shape {array.shape} dtype {array.dtype}")
    item = array.reshape(-1)[0].item()
    return item.decode("utf-8", "replace") if isinstance(item, bytes) else item


def _names(value: Any, where: Path) -> list[str]:
    """A (J,) string array or a JSON list as stripped names."""
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "US":
        value = [n.decode("utf-8", "replace") if isinstance(n, bytes) else n for n in value.tolist()]
    if not isinstance(value, list) or not value or not all(isinstance(n, str) and n.strip() for n in value):
        raise _fail(where, "field 'joint_names' must be a list of non-empty strings")
    return [n.strip() for n in value]


def _read_npy(path: Path, max_points: int) -> tuple[np.ndarray, list[str], dict[str, Any]]:
    meta = _sidecar(path, required=True)
    with open(path, "rb") as handle:
        _check_positions_header(*_header(handle, str(path), "positions"), str(path), max_points)
    try:
        positions = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        raise _fail(path, f"field 'positions' is unreadable ({error})") from None
    if "joint_names" not in meta:
        raise _fail(path.with_suffix(".json"), "missing 'joint_names'")
    return positions, _names(meta.pop("joint_names"), path.with_suffix(".json")), meta


_AXIS_COLUMN = re.compile(r"^(.+?)[_.\s:]([xyz])$", re.IGNORECASE)


def csv_joint_names(header: Sequence[str], where: Path | str) -> tuple[list[str], list[str]]:
    """The leading columns (``frame``/``time``) and joint names of a CSV header of ``<joint>_x/_y/_z`` triples."""
    columns = [c.strip() for c in header]
    lead = [c.lower() for c in itertools.takewhile(lambda c: c.lower() in ("frame", "time"), columns)]
    rest, names = columns[len(lead):], []
    if len(set(lead)) < len(lead) or not rest or len(rest) % 3:
        raise _fail(where, f"CSV header {columns[:4]}...: expected [frame,][time,] then <joint>_x,<joint>_y,<joint>_z "
                           "triples")
    for k in range(0, len(rest), 3):
        parts = [_AXIS_COLUMN.match(c) for c in rest[k:k + 3]]
        if not all(parts) or [p.group(2).lower() for p in parts] != ["x", "y", "z"] or len(
                {p.group(1) for p in parts}) != 1:
            raise _fail(where, f"CSV columns {rest[k:k + 3]} (from column {len(lead) + k + 1}) are not "
                               "<joint>_x,<joint>_y,<joint>_z")
        names.append(parts[0].group(1))
    return lead, names


def _read_csv(path: Path, max_points: int) -> tuple[np.ndarray, list[str], dict[str, Any]]:
    meta = _sidecar(path, required=False)
    lead: list[str] = []
    names: list[str] = []
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            line = handle.readline(MAX_SMALL_BYTES)
            if not line.endswith("\n") and len(line) >= MAX_SMALL_BYTES:
                raise _fail(path, f"CSV header row is longer than {MAX_SMALL_BYTES} bytes")
            lead, names = csv_joint_names(next(csv.reader([line]), []), path)
            rows = max_points // len(names)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data": T < 2 says it below
                table = np.loadtxt(handle, delimiter=",", ndmin=2, max_rows=rows + 1, dtype=np.float64)
    except SMPLFormatError:
        raise
    except (UnicodeDecodeError, ValueError, csv.Error) as error:
        raise _fail(path, f"not a numeric CSV table of {len(lead) + 3 * len(names)} columns ({error})") from None
    width = len(lead) + 3 * len(names)
    if len(table) and table.shape[1] != width:
        raise _fail(path, f"CSV rows have {table.shape[1]} columns, the header {width}")
    if len(table) > rows:
        raise _fail(path, f"more than {rows} rows of {len(names)} joints: over max_points={max_points}")
    if "joint_names" in meta and _names(meta.pop("joint_names"), path.with_suffix(".json")) != names:
        raise _fail(path.with_suffix(".json"), "'joint_names' differs from the CSV header's joints")
    if "time" in lead and len(table) >= 2:
        fps, stored = _fps_from_times(table[:, lead.index("time")], path), meta.get("fps")
        if stored is not None and not (isinstance(stored, int | float) and _same_fps(float(stored), fps)):
            raise _fail(path, f"column 'time' gives {fps:g} fps, the sidecar says fps={stored!r}")
        meta.setdefault("fps", fps)
    return table[:, len(lead):].reshape(len(table), len(names), 3), names, meta


def _fps_from_times(times: np.ndarray, path: Path) -> float:
    """The rate of a uniform seconds column (snapped to an integer within 0.01 %, as printed times round)."""
    steps = np.diff(times)
    if not np.all(np.isfinite(times)) or np.any(steps <= 0):
        raise _fail(path, "column 'time' must increase strictly (seconds)")
    fps = (len(times) - 1) / float(times[-1] - times[0])
    if np.max(np.abs(steps * fps - 1.0)) > 0.1:
        raise _fail(path, f"column 'time' is not uniform: steps from {steps.min():g} to {steps.max():g} s")
    return float(round(fps)) if abs(fps - round(fps)) <= _FPS_RTOL * fps else fps


# ---------------------------------------------------------------------------- reader
def _same_fps(a: float, b: float) -> bool:
    return abs(a - b) <= _FPS_RTOL * max(abs(a), abs(b))


def _choose(path: Path, key: str, stored: Any, given: Any, allowed: Sequence[str] | None = None) -> Any:
    """The file's value, or the argument where the file has none; a contradiction is an error."""
    if given is not None and allowed is not None and given not in allowed:
        raise ValueError(f"{key} must be one of {list(allowed)}, got {given!r}")
    if stored is None:
        if given is None:
            flag = "input-fps" if key == "fps" else key.replace("_", "-")
            raise _fail(path, f"field {key!r} is missing; pass {key}= (retarget CLI: --{flag})")
        return given
    if allowed is not None:
        stored = str(stored).strip().lower()
        if stored not in allowed:
            raise _fail(path, f"field {key!r} is {stored!r}, expected one of {list(allowed)}")
    elif isinstance(stored, bool) or not isinstance(stored, int | float):
        raise _fail(path, f"field {key!r} is {stored!r}, expected a number")
    if given is not None and (stored != given if allowed else not _same_fps(float(stored), float(given))):
        raise _fail(path, f"field {key!r} is {stored!r} but {given!r} was passed; drop the argument or fix the file")
    return stored


def load_joint_positions(path: str | os.PathLike, *, fps: float | None = None, name_map: Any = None,
                         up_axis: str | None = None, units: str | None = None,
                         max_points: int = MAX_POINTS) -> JointMotion:
    """A joint-position file (``.npz``, ``.npy`` + ``.json``, ``.csv``; see the module docstring) as a
    :class:`JointMotion`: (T, 22, 3) SMPL joints, Z-up, metres.

    ``name_map``: None (detect), a built-in skeleton name, a mapping or a JSON file (:func:`load_name_map`).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"joint-position file not found: {path}")
    readers = {".npz": _read_npz, ".npy": _read_npy, ".csv": _read_csv}
    if path.suffix.lower() not in readers:
        raise _fail(path, f"not a joint-position file: expected a suffix in {list(readers)}")
    positions, names, meta = readers[path.suffix.lower()](path, max_points)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[1] != len(names):
        raise _fail(path, f"field 'positions' has {positions.shape[1]} joints but 'joint_names' has {len(names)}")
    if len(positions) < 2:
        raise _fail(path, f"a motion needs at least 2 frames, found T={len(positions)}")
    if not np.all(np.isfinite(positions)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(positions))[0])
        raise _fail(path, f"field 'positions' has a non-finite value (NaN or inf) at index {bad}")
    keys = [normalize_name(n) for n in names]
    if len(set(keys)) < len(keys):
        repeated = sorted({n for n, k in zip(names, keys) if keys.count(k) > 1})
        raise _fail(path, f"field 'joint_names' repeats {repeated} (names match ignoring case and _-. )")
    rate = float(_choose(path, "fps", meta.get("fps"), None if fps is None else float(fps)))
    if not FPS_RANGE[0] <= rate <= FPS_RANGE[1]:
        raise _fail(path, f"field 'fps' is {rate:g}, expected {FPS_RANGE[0]:g}-{FPS_RANGE[1]:g} Hz")
    up = _choose(path, "up_axis", meta.get("up_axis"), up_axis, UP_AXES)
    unit = _choose(path, "units", meta.get("units"), units, tuple(UNITS))
    if name_map is None:
        skel = detect_skeleton(names, f"{path}: field 'joint_names'")
        resolved = load_name_map(skel)
    else:
        skel = name_map if isinstance(name_map, str) and name_map in SKELETONS else "custom"
        resolved = load_name_map(name_map)
    joints = np.einsum("sj,tjc->tsc", map_weights(resolved, names, str(path)), positions) * UNITS[unit]
    if up == "y":
        joints = joints @ Y_UP_TO_Z_UP.T
    _check_body(joints, path, unit)
    text = meta.get("text", "")
    if not isinstance(text, str):
        raise _fail(path, f"field 'text' is {text!r}, expected a string")
    return JointMotion(fps=rate, joints=joints, text=text, texts=[text] if text else [], name=path.stem,
                       source=f"joints:{skel}:{path}")


def _check_body(joints: np.ndarray, path: Path, unit: str) -> None:
    """Raise when the (T, 22, 3) metres Z-up body has an implausible size or mirrored sides."""
    j = {name: joints[:, skeleton.index(name)] for name in skeleton.JOINT_NAMES}
    size = float(np.median(np.linalg.norm(j["head"] - j["pelvis"], axis=-1)))
    lo, hi = PELVIS_HEAD_RANGE
    if not lo <= size <= hi:
        raw = size / UNITS[unit]
        fits = [u for u, scale in UNITS.items() if lo <= raw * scale <= hi]
        hint = f"; as units={fits[0]!r} it would be {raw * UNITS[fits[0]]:.2f} m" if fits else ""
        raise _fail(path, f"in units={unit!r} the pelvis-to-head distance is {size:g} m, not {lo}-{hi} m (a person)"
                          f"{hint}")
    # Handedness: toes, head and flexed knees lie to the body's front (left x up) in nearly every pose
    # (kneeling turns the toes back, but the knees then dominate); a mirrored body has them behind.
    spine = j["neck"] - j["pelvis"]
    front = np.cross(j["left_hip"] - j["right_hip"], spine)
    front /= np.maximum(np.linalg.norm(front, axis=-1, keepdims=True), 1e-9)
    ahead = j["head"] - j["neck"]
    for side in ("left", "right"):
        ahead = ahead + j[f"{side}_foot"] - j[f"{side}_ankle"] + j[f"{side}_knee"] - 0.5 * (
            j[f"{side}_hip"] + j[f"{side}_ankle"])
    if float(np.median(np.einsum("tc,tc->t", front, ahead))) < 0:
        raise _fail(path, "the body is mirrored: with its sides as named, toes, knees and head point backwards (a "
                          "left-handed coordinate frame, or left/right joint names swapped)")
    upright = float(np.median(spine[:, 2] / np.maximum(np.linalg.norm(spine, axis=-1), 1e-9)))
    if upright < 0.5:
        logger.warning("%s: the spine is far from vertical in most frames (median up component %.2f): is "
                       "up_axis right?", path, upright)


def save_joint_positions(path: str | os.PathLike, positions: np.ndarray, joint_names: Sequence[str], fps: float,
                         *, up_axis: str = "z", units: str = "m", text: str = "") -> Path:
    """Write a joint-position ``.npz`` (positions (T, J, 3) float64), atomically."""
    path = Path(path)
    positions = np.asarray(positions, dtype=np.float64)
    if path.suffix != ".npz" or positions.ndim != 3 or positions.shape[1:] != (len(joint_names), 3):
        raise ValueError(f"expected a .npz path and positions (T, {len(joint_names)}, 3), got {path}, "
                         f"{positions.shape}")
    if up_axis not in UP_AXES or units not in UNITS:
        raise ValueError(f"up_axis must be in {list(UP_AXES)} and units in {list(UNITS)}")
    arrays = {"positions": positions, "joint_names": np.array(list(joint_names), dtype=str),
              "fps": np.array(float(fps)), "up_axis": np.array(up_axis), "units": np.array(units),
              "text": np.array(text)}
    return atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))


def is_joint_positions_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` looks like a joint-position input: an ``.npz`` with ``positions`` and
    ``joint_names``, an ``.npy`` with a sidecar ``.json``, or a ``.csv`` whose header has joint triples."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            with zipfile.ZipFile(path) as archive:
                return {"positions.npy", "joint_names.npy"} <= set(archive.namelist())
        if suffix == ".npy":
            return path.with_suffix(".json").is_file()
        if suffix == ".csv":
            with open(path, newline="", encoding="utf-8-sig") as handle:
                csv_joint_names(next(csv.reader([handle.readline(MAX_SMALL_BYTES)]), []), path)
            return True
    except (OSError, zipfile.BadZipFile, UnicodeDecodeError, csv.Error, SMPLFormatError):
        return False
    return False
