"""AMASS SMPL+H / SMPL-X ``.npz`` files (Z-up)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from generation.smpl import skeleton
from generation.smpl.formats.common import _build, _existing, _fail, _read_npz
from generation.smpl.formats.fields import _frames, _gender, _rate, _require, _scalar, _shaped, _width
from generation.smpl.motion import SMPLMotion

# Width of the ``poses`` array of each SMPL family (3 numbers per joint): SMPL, SMPL+H, SMPL-X.
AMASS_POSE_WIDTHS: dict[int, str] = {72: "SMPL", 156: "SMPL+H", 165: "SMPL-X"}
AMASS_RATE_KEYS: tuple[str, ...] = ("mocap_framerate", "mocap_frame_rate")  # SMPL+H, SMPL-X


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
