"""NymeriaPlus SMPL ``.npz`` files, their timestamps and frame rate, narration CSVs, and 5-10 s
narrated clips."""

from __future__ import annotations

import csv
import math
import os
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from generation.smpl import skeleton
from generation.smpl.formats.common import _build, _existing, _fail, _read_npz
from generation.smpl.formats.fields import _field, _frames, _gender, _rate, _require, _shaped, _string, _width
from generation.smpl.formats.resample import _interpolate
from generation.smpl.motion import SMPLMotion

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


class TextSegment(NamedTuple):
    """A narration: seconds from the motion's first frame, and its text."""

    start_s: float
    end_s: float
    text: str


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
