"""Reading any SMPL ``.npz`` by its fields."""

from __future__ import annotations

import os

from generation.smpl.formats.amass import _amass_from_arrays
from generation.smpl.formats.common import _existing, _fail, _read_npz
from generation.smpl.formats.nymeria import load_nymeria
from generation.smpl.formats.zerowbc import _own_from_arrays
from generation.smpl.motion import SMPLMotion


def load_smpl(path: str | os.PathLike) -> SMPLMotion:
    """Any SMPL ``.npz`` of these formats, chosen by its fields (ZeroWBC, AMASS, or NymeriaPlus without narrations)."""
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
