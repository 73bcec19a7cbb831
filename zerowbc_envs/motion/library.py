"""MotionLibrary: an ordered, named collection of clips at one frame rate.

Only the collection lives here: clips resampled to a common rate, their names,
ratings and lengths. Environments build their own batched arrays from
:attr:`MotionLibrary.clips` (see DESIGN.md, section 4).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from zerowbc_envs.motion.builtin import builtin_clips
from zerowbc_envs.motion.clip import MotionClip, MotionFormatError
from zerowbc_envs.motion.formats import SUPPORTED_SUFFIXES, load_motion
from zerowbc_envs.motion.resample import resample

logger = logging.getLogger(__name__)

DEFAULT_FPS = 50.0


class MotionLibrary:
    """Clips in a fixed order, each resampled to ``fps``; names must be unique."""

    def __init__(self, clips: Sequence[MotionClip], fps: float = DEFAULT_FPS) -> None:
        if len(clips) == 0:
            raise ValueError("a MotionLibrary needs at least one clip")
        self._fps = float(fps)
        self._clips = tuple(resample(clip, self._fps) for clip in clips)
        self._index: dict[str, int] = {}
        for i, clip in enumerate(self._clips):
            if clip.name in self._index:
                raise ValueError(f"duplicate clip name {clip.name!r} (clips {self._index[clip.name]} and {i}); "
                                 f"names identify clips, rename one")
            self._index[clip.name] = i

    @classmethod
    def builtin(cls, fps: float = DEFAULT_FPS) -> MotionLibrary:
        """The clips of :mod:`zerowbc_envs.motion.builtin`."""
        return cls(builtin_clips(), fps)

    @classmethod
    def from_folder(cls, path: str | os.PathLike, fps: float = DEFAULT_FPS, *,
                    skip_invalid: bool = False, joint_order: str | None = None,
                    csv_quat_order: str = "xyzw") -> MotionLibrary:
        """Every motion file (``.npz``, ``.csv``, ``.pkl``) directly in ``path``, by file name.

        ``joint_order`` and ``csv_quat_order`` are passed to :func:`load_motion`.

        A file that does not read raises :class:`MotionFormatError` naming it, unless
        ``skip_invalid``: then the good files load and one warning lists every bad one with its
        reason (no readable file at all is still an error).
        """
        folder = Path(path)
        if not folder.is_dir():
            raise FileNotFoundError(f"motion folder not found: {folder}")
        files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in SUPPORTED_SUFFIXES)
        clips, bad = [], []
        for file in files:
            try:
                clips.append(load_motion(file, joint_order=joint_order, csv_quat_order=csv_quat_order))
            except MotionFormatError as error:
                if not skip_invalid:
                    raise
                bad.append(str(error))
        if bad:
            logger.warning("skipped %d of %d motion files in %s (pass --strict to make this an error):\n  %s",
                           len(bad), len(files), folder, "\n  ".join(bad))
        if not clips:
            raise ValueError(f"no readable motion files ({', '.join(SUPPORTED_SUFFIXES)}) in {folder}"
                             + (f": {len(bad)} unreadable, the first: {bad[0]}" if bad else ""))
        return cls(clips, fps)

    # ------------------------------------------------------------------ access
    @property
    def clips(self) -> tuple[MotionClip, ...]:
        return self._clips

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._index)

    @property
    def difficulties(self) -> np.ndarray:
        """(N,) int ratings, 0 for unrated clips."""
        return np.array([clip.difficulty for clip in self._clips], dtype=int)

    @property
    def num_frames(self) -> np.ndarray:
        """(N,) int frame counts at :attr:`fps`."""
        return np.array([clip.num_frames for clip in self._clips], dtype=int)

    @property
    def fps(self) -> float:
        return self._fps

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no clip named {name!r}; the library has {list(self._index)}") from None

    def __len__(self) -> int:
        return len(self._clips)

    def __getitem__(self, key: int | str) -> MotionClip:
        return self._clips[self.index(key) if isinstance(key, str) else key]

    def __iter__(self) -> Iterator[MotionClip]:
        return iter(self._clips)

    def __repr__(self) -> str:
        return f"MotionLibrary({len(self)} clips at {self._fps:g} fps: {', '.join(self.names)})"
