"""Readers (and our own writer) for the human-motion datasets of the paper, into :class:`SMPLMotion`
or :class:`JointMotion`, and frame-rate conversion.

==================  =============================================================================
format              layout
==================  =============================================================================
ZeroWBC SMPL        ``.npz``: ``format`` = "zerowbc-smpl", ``format_version``, ``fps``, ``pose (T,66)``,
                    ``trans (T,3)``, optional ``betas (K,)``, ``text``, ``texts (M,)``, ``up_axis``,
                    ``name``, ``source``, ``gender``
AMASS SMPL+H        ``.npz``: ``poses (N,156)``, ``trans (N,3)``, ``betas``, ``gender``,
                    ``mocap_framerate``
AMASS SMPL-X        ``.npz``: ``root_orient (N,3)``, ``pose_body (N,63)``, ``trans``, ``betas``,
                    ``gender``, ``mocap_frame_rate``; some releases also (or only) ``poses (N,165)``
NymeriaPlus SMPL    ``.npz``: ``betas (N,10)``, ``body_pose (N,69)``, ``global_orient (N,3)``,
                    ``transl (N,3)``, ``timestamps (N,)`` in µs; narrations in ``.csv`` files with
                    ``start_time``, ``end_time`` and text columns ("Describe my atomic actions", ...)
HumanML3D           ``new_joints/<id>.npy (T,22,3)`` at 20 fps; ``texts/<id>.txt`` lines
                    ``caption#word/POS word/POS ...#start#end``; ``train.txt`` / ``test.txt`` id lists
==================  =============================================================================

Pose layouts. Every SMPL family (SMPL 24 joints, SMPL+H 52, SMPL-X 55) starts with the global
orientation and the same 21 body joints, so the first 66 pose numbers are the 22-joint pose this
project uses (hands, jaw and eyes are dropped). Nymeria's ``body_pose`` has no global orientation
(23 joints), so its first 63 numbers are joints 1-21.

Worlds. AMASS is Z-up (``up_axis='z'``). Nymeria's world is *assumed* Z-up (gravity along -z, as in
Project Aria's gravity-aligned world frame); a file may say otherwise with an ``up_axis`` key ('y' or
'z'), and the ``up_axis`` argument of :func:`load_nymeria` overrides both. HumanML3D joints are
converted into the Z-up world, see :func:`humanml3d_to_world`.

Errors are :class:`SMPLFormatError` naming the file, the field (or CSV row and column, or text
line) and the expected layout; a missing file raises :class:`FileNotFoundError`. Arrays are read
without unpickling. Writes go through a temporary file and ``os.replace``.
"""

from __future__ import annotations

import csv
import math
import os
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP, JointMotion, SMPLFormatError, SMPLMotion
from zerowbc_envs.motion.resample import lerp_frames, resample_times, slerp_frames
from zerowbc_envs.utils import rotations as rot
from zerowbc_envs.utils.arrays import checked_array
from zerowbc_envs.utils.atomic import atomic_write

SMPL_FORMAT = "zerowbc-smpl"
SMPL_FORMAT_VERSION = 1
# Width of the ``poses`` array of each SMPL family (3 numbers per joint): SMPL, SMPL+H, SMPL-X.
AMASS_POSE_WIDTHS: dict[int, str] = {72: "SMPL", 156: "SMPL+H", 165: "SMPL-X"}
AMASS_RATE_KEYS: tuple[str, ...] = ("mocap_framerate", "mocap_frame_rate")  # SMPL+H, SMPL-X
NYMERIA_BODY_POSE_WIDTHS: tuple[int, ...] = (63, 69)  # 21 body joints (+ 2 hands)
NYMERIA_TEXT_COLUMN = "Describe my atomic actions"
# Frame rates a derived (timestamp) rate may snap to, and how close it must be (relative).
STANDARD_FRAME_RATES: tuple[float, ...] = (
    10.0, 12.0, 15.0, 20.0, 24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 90.0, 100.0, 120.0, 150.0, 200.0, 240.0,
    250.0, 300.0, 360.0, 480.0,
)
FRAME_RATE_REL_TOL = 0.02
# Frames whose timestamps stray from the uniform grid by more than this (in frames) are resampled
# onto it; a step longer than MAX_GAP_FRAMES frame intervals is an error (nothing to interpolate).
UNIFORM_TOL_FRAMES = 0.25
MAX_GAP_FRAMES = 5.0
US_PER_S = 1e6
HUMANML3D_FPS = 20.0
GENDERS: tuple[str, ...] = ("neutral", "male", "female")
_FPS_ATOL = 1e-9
_PICKLED = object()  # marks an npz field that holds a pickled object (never unpickled)


class TextSegment(NamedTuple):
    """A narration: seconds from the motion's first frame, and its text."""

    start_s: float
    end_s: float
    text: str


@dataclass(frozen=True)
class Caption:
    """One line of a HumanML3D text file. ``start_s == end_s == 0`` means the whole clip."""

    text: str
    tokens: tuple[str, ...]
    start_s: float = 0.0
    end_s: float = 0.0

    @property
    def whole_clip(self) -> bool:
        return self.start_s == 0.0 and self.end_s == 0.0


# ---------------------------------------------------------------------------- checks and io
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


def _build(path: Path, fmt: str, **fields: Any) -> SMPLMotion:
    # Named by the full path while it is checked, so any error names the file; then by its stem.
    motion = SMPLMotion(name=str(path), source=f"{fmt}:{path}", **fields)
    motion.name = path.stem
    return motion


# ---------------------------------------------------------------------------- ZeroWBC SMPL .npz
def save_smpl_motion(motion: SMPLMotion, path: str | os.PathLike) -> Path:
    """Write ``motion`` as a ZeroWBC SMPL ``.npz`` (float64 arrays, atomically)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"SMPL motions are saved as .npz, got {path}")
    arrays: dict[str, np.ndarray] = {
        "format": np.array(SMPL_FORMAT), "format_version": np.array(SMPL_FORMAT_VERSION),
        "fps": np.array(float(motion.fps)), "pose": motion.pose, "trans": motion.trans,
        "text": np.array(motion.text), "texts": np.array(list(motion.texts), dtype=str),
        "up_axis": np.array(motion.up_axis), "name": np.array(motion.name), "source": np.array(motion.source),
        "gender": np.array(motion.gender),
    }
    if motion.betas is not None:
        arrays["betas"] = motion.betas
    return atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))


def load_smpl_motion(path: str | os.PathLike) -> SMPLMotion:
    """Read a file written by :func:`save_smpl_motion`."""
    path = _existing(path)
    return _own_from_arrays(_read_npz(path), path)


def _own_from_arrays(arrays: dict[str, Any], path: Path) -> SMPLMotion:
    if _string(arrays, "format", path) != SMPL_FORMAT:
        hint = ("a G1 MotionClip file (zerowbc_envs.motion.formats.load_motion reads it)" if "joint_pos" in arrays
                else "AMASS and Nymeria files are read by load_amass / load_nymeria, or load_smpl")
        raise _fail(path, f"not a ZeroWBC SMPL motion file (field 'format' is not {SMPL_FORMAT!r}); {hint}")
    version = int(_scalar(arrays, "format_version", path)) if "format_version" in arrays else -1
    if version != SMPL_FORMAT_VERSION:
        raise _fail(path, f"field 'format_version' is {version}, this reader knows {SMPL_FORMAT_VERSION}")
    _require(arrays, ("fps", "pose", "trans"), path, "ZeroWBC SMPL .npz")
    dims: dict[str, int] = {}
    pose = _shaped(arrays, "pose", ("N", skeleton.POSE_DIM), path, dims)
    trans = _shaped(arrays, "trans", ("N", 3), path, dims)
    _frames(dims, path)
    betas = _shaped(arrays, "betas", ("K",), path, dims) if "betas" in arrays else None
    up_axis = _string(arrays, "up_axis", path, "z")
    if up_axis not in ("y", "z"):
        raise _fail(path, f"field 'up_axis' is {up_axis!r}, expected 'y' or 'z'")
    motion = SMPLMotion(
        fps=_rate(_scalar(arrays, "fps", path), path, "fps"), pose=pose, trans=trans, betas=betas,
        text=_string(arrays, "text", path), texts=_strings(arrays, "texts", path), up_axis=up_axis,
        name=str(path), source=_string(arrays, "source", path), gender=_gender(arrays, path),
    )
    motion.name = _string(arrays, "name", path) or path.stem
    return motion


# ---------------------------------------------------------------------------- AMASS
def load_amass(path: str | os.PathLike) -> SMPLMotion:
    """An AMASS ``.npz`` (SMPL+H ``poses``, or SMPL-X ``root_orient`` + ``pose_body`` or ``poses``), Z-up.

    When a file has both layouts, ``root_orient`` / ``pose_body`` are read. ``betas`` and ``gender``
    are optional (none / neutral).
    """
    path = _existing(path)
    return _amass_from_arrays(_read_npz(path), path)


def _amass_from_arrays(arrays: dict[str, Any], path: Path) -> SMPLMotion:
    rate_key = next((key for key in AMASS_RATE_KEYS if key in arrays), None)
    if rate_key is None:
        raise _fail(path, f"missing the frame rate field of an AMASS .npz ({' or '.join(AMASS_RATE_KEYS)}); "
                          f"found {sorted(arrays)}")
    fps = _rate(_scalar(arrays, rate_key, path), path, rate_key)
    dims: dict[str, int] = {}
    if "root_orient" in arrays and "pose_body" in arrays:
        root = _shaped(arrays, "root_orient", ("N", 3), path, dims)
        body = _shaped(arrays, "pose_body", ("N", 3 * (skeleton.NUM_POSED_JOINTS - 1)), path, dims)
        pose = np.concatenate((root, body), axis=1)
    elif "poses" in arrays:
        pose = _width(arrays, "poses", tuple(AMASS_POSE_WIDTHS), path, dims)[:, :skeleton.POSE_DIM]
    else:
        raise _fail(path, "missing the pose fields of an AMASS .npz: 'poses (N,156|165)' (SMPL+H / SMPL-X) or "
                          f"'root_orient (N,3)' + 'pose_body (N,63)' (SMPL-X); found {sorted(arrays)}")
    _require(arrays, ("trans",), path, "AMASS .npz")
    trans = _shaped(arrays, "trans", ("N", 3), path, dims)
    _frames(dims, path)
    betas = _shaped(arrays, "betas", ("K",), path, dims) if "betas" in arrays else None
    return _build(path, "amass", fps=fps, pose=pose, trans=trans, betas=betas, up_axis="z",
                  gender=_gender(arrays, path))


# ---------------------------------------------------------------------------- Nymeria
def frame_rate_from_timestamps(timestamps_us: np.ndarray, path: str | os.PathLike = "timestamps") -> float:
    """The standard frame rate nearest ``1e6 / median(diff(timestamps))``.

    Raises ("unknown frame rate") when fewer than 2 timestamps, when they do not strictly increase,
    or when the median rate is not within :data:`FRAME_RATE_REL_TOL` of a rate in
    :data:`STANDARD_FRAME_RATES`.
    """
    path = Path(path)
    stamps = np.asarray(timestamps_us)
    if stamps.ndim != 1 or len(stamps) < 2:
        raise _fail(path, f"unknown frame rate: field 'timestamps' needs shape (N,) with N >= 2, got {stamps.shape}")
    steps = np.diff(stamps).astype(np.float64)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise _fail(path, f"unknown frame rate: field 'timestamps' is not strictly increasing "
                          f"(frame {i}: {stamps[i]} µs, frame {i + 1}: {stamps[i + 1]} µs)")
    raw = US_PER_S / float(np.median(steps))
    nearest = min(STANDARD_FRAME_RATES, key=lambda rate: abs(rate - raw))
    if abs(raw - nearest) > FRAME_RATE_REL_TOL * nearest:
        raise _fail(path, f"unknown frame rate: the median step of field 'timestamps' is {np.median(steps):.1f} µs "
                          f"= {raw:.3f} Hz, not within {FRAME_RATE_REL_TOL:.0%} of a standard rate "
                          f"{list(STANDARD_FRAME_RATES)}; pass fps= to set it")
    return nearest


def load_nymeria(npz_path: str | os.PathLike, narration_csv: str | os.PathLike | None = None,
                 text_column: str = NYMERIA_TEXT_COLUMN, *, fps: float | None = None,
                 time_unit: str | None = None, up_axis: str | None = None) -> tuple[SMPLMotion, list[TextSegment]]:
    """A NymeriaPlus SMPL ``.npz``, and the narrations of ``narration_csv`` (empty list when None).

    Frame rate: from the timestamps (:func:`frame_rate_from_timestamps`); frames whose timestamps
    stray from the uniform grid at that rate (jitter, a dropped frame, a 29.97 Hz clock) are
    resampled onto it by their timestamps (slerp / lerp); a gap over :data:`MAX_GAP_FRAMES` frames
    is an error. With ``fps`` given the frames are taken as uniformly spaced at ``fps`` and the
    timestamps (optional then) only set the time origin of the narrations.

    ``betas (N,10)`` are per frame; the motion keeps their mean. ``body_pose`` may be (N,69) or
    (N,63); its first 63 numbers are joints 1-21. The world is Z-up unless the file has an
    ``up_axis`` key or ``up_axis`` is given. ``time_unit`` and ``text_column``: see
    :func:`load_nymeria_narrations`.
    """
    path = _existing(npz_path)
    arrays = _read_npz(path)
    _require(arrays, ("global_orient", "body_pose", "transl"), path, "NymeriaPlus SMPL .npz")
    dims: dict[str, int] = {}
    root = _shaped(arrays, "global_orient", ("N", 3), path, dims)
    body = _width(arrays, "body_pose", NYMERIA_BODY_POSE_WIDTHS, path, dims)[:, :3 * (skeleton.NUM_POSED_JOINTS - 1)]
    trans = _shaped(arrays, "transl", ("N", 3), path, dims)
    _frames(dims, path)
    betas = None
    if "betas" in arrays:
        ndim = np.asarray(_field(arrays, "betas", path)).ndim
        betas = _shaped(arrays, "betas", ("N", "K") if ndim == 2 else ("K",), path, dims)
        betas = betas.mean(axis=0) if betas.ndim == 2 else betas
    up = up_axis if up_axis is not None else _string(arrays, "up_axis", path, "z")
    if up not in ("y", "z"):
        raise _fail(path, f"up axis {up!r} ({'argument' if up_axis is not None else 'field'} 'up_axis'), "
                          "expected 'y' or 'z'")
    stamps = None
    if "timestamps" in arrays:
        raw = np.asarray(_field(arrays, "timestamps", path))
        if raw.shape != (dims["N"],) or not np.issubdtype(raw.dtype, np.number):
            raise _fail(path, f"field 'timestamps' has shape {raw.shape} dtype {raw.dtype}, expected ({dims['N']},) "
                              "numbers (µs)")
        if not np.all(np.isfinite(raw)):
            raise _fail(path, f"field 'timestamps' has a non-finite value at index {int(np.argmax(~np.isfinite(raw)))}")
        stamps = raw.astype(np.int64) if raw.dtype.kind in "iu" else raw.astype(np.float64)
    elif fps is None:
        raise _fail(path, "missing field 'timestamps' (µs) from which the frame rate comes; pass fps= to set it")
    rate = _rate(float(fps), path, "fps argument") if fps is not None else frame_rate_from_timestamps(stamps, path)
    motion = _build(path, "nymeria", fps=rate, pose=np.concatenate((root, body), axis=1), trans=trans,
                    betas=betas, up_axis=up, gender=_gender(arrays, path))
    if fps is None:
        motion = _on_uniform_grid(motion, stamps, path)
    start_us = 0.0 if stamps is None else float(stamps[0])
    segments: list[TextSegment] = []
    if narration_csv is not None:
        span_us = (start_us, start_us + motion.duration * US_PER_S)
        segments = load_nymeria_narrations(narration_csv, span_us, text_column, time_unit=time_unit)
    return motion, segments


def _on_uniform_grid(motion: SMPLMotion, stamps: np.ndarray, path: Path) -> SMPLMotion:
    fps = motion.fps
    times = (stamps - stamps[0]).astype(np.float64) / US_PER_S
    steps = np.diff(times)
    if np.any(steps > MAX_GAP_FRAMES / fps):
        i = int(np.argmax(steps > MAX_GAP_FRAMES / fps))
        raise _fail(path, f"field 'timestamps' has a gap of {steps[i]:.3f} s between frames {i} and {i + 1} "
                          f"(more than {MAX_GAP_FRAMES:g} frames at {fps:g} Hz); split the recording there")
    if np.max(np.abs(times - np.arange(len(times)) / fps)) <= UNIFORM_TOL_FRAMES / fps:
        return motion
    count = int(round(times[-1] * fps)) + 1
    return _interpolate(motion, times, np.minimum(np.arange(count) / fps, times[-1]), fps)


def load_nymeria_narrations(csv_path: str | os.PathLike, span_us: tuple[float, float],
                            text_column: str = NYMERIA_TEXT_COLUMN, *,
                            time_unit: str | None = None) -> list[TextSegment]:
    """Narration rows as segments in seconds from the motion's first frame, clipped to the motion.

    ``span_us`` is the motion's first and last time on its timestamps' clock (µs). ``start_time`` /
    ``end_time`` are µs or s on that same clock; ``time_unit`` ('us' or 's') says which, else it is
    detected: a unit fits when more than half of the rows then overlap ``span_us``. When both fit
    (only when the clock starts near 0) seconds win, since read as µs every narration would lie in
    the first millionth of the recording. Rows with empty text are skipped, as are rows wholly
    outside the motion.
    """
    if time_unit not in (None, "us", "s"):
        raise ValueError(f"time_unit must be 'us', 's' or None (detect), got {time_unit!r}")
    path = _existing(csv_path, "narration file")
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            reader = csv.DictReader(handle)
            columns = [name.strip() for name in (reader.fieldnames or [])]
            missing = [name for name in ("start_time", "end_time", text_column) if name not in columns]
            if missing:
                raise _fail(path, f"missing columns {missing} of a Nymeria narration CSV (found {columns})")
            reader.fieldnames = columns
            rows: list[tuple[int, float, float, str]] = []
            for row in reader:
                times = [_csv_time(row.get(key), path, reader.line_num, key) for key in ("start_time", "end_time")]
                text = (row.get(text_column) or "").strip()
                if times[1] < times[0]:
                    raise _fail(path, f"row {reader.line_num}: end_time {times[1]} is before start_time {times[0]}")
                if text:
                    rows.append((reader.line_num, times[0], times[1], text))
    except (UnicodeDecodeError, csv.Error) as error:
        raise _fail(path, f"not a readable CSV file ({error})") from None
    if not rows:
        return []
    start = np.array([r[1] for r in rows])
    end = np.array([r[2] for r in rows])
    unit = time_unit if time_unit is not None else _detect_time_unit(start, end, span_us, path)
    scale = 1.0 if unit == "us" else US_PER_S
    duration = (span_us[1] - span_us[0]) / US_PER_S
    start_s = (start * scale - span_us[0]) / US_PER_S
    end_s = (end * scale - span_us[0]) / US_PER_S
    keep = (end_s >= 0.0) & (start_s <= duration)
    return [TextSegment(float(max(s, 0.0)), float(min(e, duration)), row[3])
            for s, e, row, k in zip(start_s, end_s, rows, keep, strict=True) if k]


def _csv_time(cell: str | None, path: Path, line: int, column: str) -> float:
    try:
        value = float(cell if cell is not None else "")
    except ValueError:
        raise _fail(path, f"row {line} column {column!r} is {cell!r}, expected a number (µs or s)") from None
    if not math.isfinite(value):
        raise _fail(path, f"row {line} column {column!r} is {value}, expected a finite number")
    return value


def _detect_time_unit(start: np.ndarray, end: np.ndarray, span_us: tuple[float, float], path: Path) -> str:
    def fits(scale: float) -> bool:
        overlap = (end * scale >= span_us[0]) & (start * scale <= span_us[1])
        return bool(np.mean(overlap) > 0.5)

    if fits(US_PER_S):
        return "s"
    if fits(1.0):
        return "us"
    raise _fail(path, f"columns 'start_time'/'end_time' span [{start.min():g}, {end.max():g}], which neither as µs nor "
                      f"as s overlaps the motion's timestamps [{span_us[0]:g}, {span_us[1]:g}] µs; "
                      "pass time_unit='us' or 's'")


def nymeria_segments(motion: SMPLMotion, narrations: list[TextSegment], min_s: float = 5.0,
                     max_s: float = 10.0) -> list[SMPLMotion]:
    """Clips of ``min_s``-``max_s`` seconds (the paper's 5-10 s), each with its narration as text.

    A narration shorter than ``min_s`` gets a ``min_s`` window centred on it (shifted to stay inside
    the motion); one longer than ``max_s`` is cut into equal pieces no longer than ``max_s`` (or, when
    those would be shorter than ``min_s``, into ``max_s`` pieces with the remainder dropped). Windows
    land on whole frames, so durations may differ from the bounds by up to one frame. A motion
    shorter than ``min_s`` gives no clips.
    """
    if not 0 < min_s <= max_s:
        raise ValueError(f"need 0 < min_s <= max_s, got min_s={min_s}, max_s={max_s}")
    total = motion.duration
    clips: list[SMPLMotion] = []
    for start, end, text in narrations:
        start, end = max(start, 0.0), min(end, total)
        if end < start or total < min_s:
            continue
        for lo, hi in _windows(start, end, total, min_s, max_s):
            i0, i1 = int(round(lo * motion.fps)), int(round(hi * motion.fps))
            if i1 - i0 < 1:
                continue
            clips.append(replace(
                motion, pose=motion.pose[i0:i1 + 1].copy(), trans=motion.trans[i0:i1 + 1].copy(), text=text,
                texts=[text], name=f"{motion.name}_{len(clips):05d}",
                source=f"{motion.source}@{i0 / motion.fps:.3f}-{i1 / motion.fps:.3f}s",
            ))
    return clips


def _windows(start: float, end: float, total: float, min_s: float, max_s: float) -> list[tuple[float, float]]:
    length = end - start
    if length < min_s:
        lo = min(max(0.5 * (start + end) - 0.5 * min_s, 0.0), total - min_s)
        return [(lo, lo + min_s)]
    if length <= max_s:
        return [(start, end)]
    count = math.ceil(length / max_s)
    piece = length / count
    if piece < min_s:
        count, piece = int(length // max_s), max_s
    return [(start + k * piece, start + (k + 1) * piece) for k in range(count)]


# ---------------------------------------------------------------------------- HumanML3D
def humanml3d_to_world(joints: np.ndarray) -> np.ndarray:
    """HumanML3D joint positions (..., 3) into the Z-up world: ``p = Y_UP_TO_Z_UP @ p_h = (z, x, y)``.

    HumanML3D made its joints from AMASS (Z-up) as ``p_h = (-x_a, z_a, y_a)``: a y/z swap (a
    reflection) followed by negating x, which makes the whole a proper rotation, and then turned
    each clip to face +z at frame 0 with the floor at y = 0. So HumanML3D shares SMPL's body
    convention: Y-up, facing +z, the person's left along +x. Undoing both steps gives AMASS's Z-up
    world, ``(-x_h, z_h, y_h)``, facing +y; a -90° yaw then faces +x, which is ``Y_UP_TO_Z_UP``.
    (Un-negating x alone and then applying ``Y_UP_TO_Z_UP`` would mirror the motion: the left side
    would land at -y.) The floor stays at z = 0.
    """
    return np.asarray(joints, dtype=np.float64) @ Y_UP_TO_Z_UP.T


def world_to_humanml3d(joints: np.ndarray) -> np.ndarray:
    """The inverse of :func:`humanml3d_to_world`."""
    return np.asarray(joints, dtype=np.float64) @ Y_UP_TO_Z_UP


def load_humanml3d_captions(path: str | os.PathLike) -> list[Caption]:
    """Every line of a HumanML3D ``texts/<id>.txt``: ``caption#word/POS ...#start#end`` (seconds).

    ``0.0#0.0`` means the whole clip; NaN spans are read as 0.0, as HumanML3D's own loader does.
    Blank lines are skipped; a line without the four '#'-separated fields is an error.
    """
    path = _existing(path, "HumanML3D text file")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as error:
        raise _fail(path, f"not a UTF-8 text file ({error})") from None
    captions = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        parts = line.strip().rsplit("#", 3)
        if len(parts) != 4 or not parts[0].strip():
            raise _fail(path, f"line {number} is {line!r}, expected 'caption#word/POS word/POS ...#start#end'")
        span = []
        for field_name, cell in (("start", parts[2]), ("end", parts[3])):
            try:
                value = float(cell)
            except ValueError:
                raise _fail(path, f"line {number}: {field_name} is {cell!r}, expected seconds "
                                  "(0.0#0.0 for the whole clip)") from None
            span.append(0.0 if math.isnan(value) else value)
        if span[0] < 0 or (span[1] < span[0] and span != [0.0, 0.0]) or not all(map(math.isfinite, span)):
            raise _fail(path, f"line {number}: span {span[0]}#{span[1]} is not 0 <= start <= end seconds")
        captions.append(Caption(parts[0].strip(), tuple(parts[1].split()), span[0], span[1]))
    return captions


def load_humanml3d(root_dir: str | os.PathLike, motion_id: str) -> JointMotion:
    """``new_joints/<id>.npy`` in the Z-up world (:func:`humanml3d_to_world`) at 20 fps.

    ``texts`` are the captions of ``texts/<id>.txt`` that describe the whole clip (``text`` is the
    first); captions of a sub-span are read with :func:`load_humanml3d_captions` and cut out with
    :func:`humanml3d_caption_clip`.
    """
    root = Path(root_dir)
    path = _existing(root / "new_joints" / f"{motion_id}.npy", "HumanML3D joint file")
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        raise _fail(path, f"not a readable .npy joint array ({error})") from None
    if not isinstance(array, np.ndarray) or array.ndim != 3 or array.shape[1:] != (skeleton.NUM_POSED_JOINTS, 3):
        raise _fail(path, f"joint array has shape {getattr(array, 'shape', None)}, expected (T, 22, 3)")
    if not np.issubdtype(array.dtype, np.number):
        raise _fail(path, f"joint array has dtype {array.dtype}, expected floats")
    if len(array) < 2:
        raise _fail(path, f"a motion needs at least 2 frames, found T={len(array)}")
    if not np.all(np.isfinite(array)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise _fail(path, f"joint array has a non-finite value (NaN or inf) at index {bad}")
    captions = load_humanml3d_captions(root / "texts" / f"{motion_id}.txt")
    return JointMotion(fps=HUMANML3D_FPS, joints=humanml3d_to_world(array),
                       texts=[c.text for c in captions if c.whole_clip], name=str(motion_id),
                       source=f"humanml3d:{path}")


def humanml3d_caption_clip(motion: JointMotion, caption: Caption) -> JointMotion:
    """The frames ``int(start * fps):int(end * fps)`` that ``caption`` describes (HumanML3D's slicing),
    with it as the text; the whole motion for a whole-clip caption."""
    if caption.whole_clip:
        return replace(motion, text=caption.text, texts=[caption.text])
    i0, i1 = int(caption.start_s * motion.fps), min(int(caption.end_s * motion.fps), motion.num_frames)
    if i1 - i0 < 2:
        raise SMPLFormatError(f"{motion.name}: caption span {caption.start_s}-{caption.end_s} s holds "
                              f"{max(i1 - i0, 0)} frames of the {motion.num_frames}-frame motion")
    return replace(motion, joints=motion.joints[i0:i1].copy(), text=caption.text, texts=[caption.text],
                   name=f"{motion.name}@{caption.start_s:g}-{caption.end_s:g}")


def iter_humanml3d(root_dir: str | os.PathLike, split_file: str | os.PathLike | None = None) -> Iterator[JointMotion]:
    """The motions of a split (``split_file``: a path, or a name such as 'train' / 'test.txt' inside
    ``root_dir``, one id a line), or of every ``new_joints/*.npy`` in name order when None."""
    root = Path(root_dir)
    if split_file is None:
        ids = sorted(p.stem for p in (root / "new_joints").glob("*.npy"))
    else:
        split = Path(split_file)
        if not split.is_file():
            split = root / (split.name if split.suffix else f"{split.name}.txt")
        split = _existing(split, "HumanML3D split file")
        ids = [line.strip() for line in split.read_text(encoding="utf-8").splitlines() if line.strip()]
    for motion_id in ids:
        yield load_humanml3d(root, motion_id)


# ---------------------------------------------------------------------------- dispatch
def load_smpl(path: str | os.PathLike) -> SMPLMotion:
    """Any SMPL ``.npz`` above, chosen by its fields (ZeroWBC, AMASS, or NymeriaPlus without narrations)."""
    path = _existing(path)
    arrays = _read_npz(path)
    if "format" in arrays:
        return _own_from_arrays(arrays, path)
    if "poses" in arrays or "pose_body" in arrays:
        return _amass_from_arrays(arrays, path)
    if "body_pose" in arrays:
        return load_nymeria(path)[0]
    raise _fail(path, f"not a known SMPL motion file: no 'format' (ZeroWBC), 'poses'/'pose_body' (AMASS) or "
                      f"'body_pose' (Nymeria) field; found {sorted(arrays)}")


# ---------------------------------------------------------------------------- frame rate
def _bracket(src_times: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each time, the increasing source times ``i0 < i1`` around it and the weight of ``i1``."""
    x = np.clip(times, src_times[0], src_times[-1])
    i1 = np.clip(np.searchsorted(src_times, x, side="right"), 1, len(src_times) - 1)
    i0 = i1 - 1
    return i0, i1, (x - src_times[i0]) / (src_times[i1] - src_times[i0])


def _interpolate(motion: SMPLMotion, src_times: np.ndarray, times: np.ndarray, fps: float) -> SMPLMotion:
    i0, i1, w = _bracket(src_times, times)
    quats = rot.axis_angle_to_quat(motion.pose.reshape(motion.num_frames, skeleton.NUM_POSED_JOINTS, 3))
    pose = rot.quat_to_axis_angle(slerp_frames(quats, i0, i1, w)).reshape(len(times), skeleton.POSE_DIM)
    return replace(motion, fps=fps, pose=pose, trans=lerp_frames(motion.trans, i0, i1, w))


def _check_fps(fps: float) -> float:
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps}")
    return fps


def resample_smpl(motion: SMPLMotion, fps: float) -> SMPLMotion:
    """``motion`` at ``fps``: joint rotations slerped (as quaternions), translation lerped.

    The grid is :func:`zerowbc_envs.motion.resample.resample_times` (t = 0 first, the last frame as
    near the source's end as the grid allows). The same object when the rate already matches.
    """
    fps = _check_fps(fps)
    if abs(motion.fps - fps) <= _FPS_ATOL:
        return motion
    if motion.num_frames < 2:
        return replace(motion, fps=fps)
    src_times = np.arange(motion.num_frames) / motion.fps
    return _interpolate(motion, src_times, resample_times(motion.num_frames, motion.fps, fps), fps)


def resample_joints(motion: JointMotion, fps: float) -> JointMotion:
    """``motion`` at ``fps`` with joint positions lerped (same grid as :func:`resample_smpl`)."""
    fps = _check_fps(fps)
    if abs(motion.fps - fps) <= _FPS_ATOL:
        return motion
    if motion.num_frames < 2:
        return replace(motion, fps=fps)
    src_times = np.arange(motion.num_frames) / motion.fps
    i0, i1, w = _bracket(src_times, resample_times(motion.num_frames, motion.fps, fps))
    return replace(motion, fps=fps, joints=lerp_frames(motion.joints, i0, i1, w))
