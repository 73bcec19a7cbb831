"""The ZeroWBC SMPL ``.npz``: our own writer and its reader."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from generation.smpl import skeleton
from generation.smpl.formats.common import _existing, _fail, _read_npz
from generation.smpl.formats.fields import _frames, _gender, _rate, _require, _scalar, _shaped, _string, _strings
from generation.smpl.motion import SMPLMotion
from zerowbc_envs.utils.atomic import atomic_write

SMPL_FORMAT = "zerowbc-smpl"
SMPL_FORMAT_VERSION = 1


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
