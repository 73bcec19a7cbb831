"""HumanML3D joint files and captions, and its Y-up frame <-> the Z-up world."""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from generation.smpl import skeleton
from generation.smpl.formats.common import _existing, _fail
from generation.smpl.motion import Y_UP_TO_Z_UP, JointMotion, SMPLFormatError

HUMANML3D_FPS = 20.0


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
