"""MotionClip: one G1 reference motion with its interaction targets, and its on-disk format.

On disk a clip is one ``.npz`` file of named arrays (``T`` frames, ``B`` bodies):

=================  ===========  ==========================================================
key                shape        meaning
=================  ===========  ==========================================================
format_version     ()           int, currently 1
fps                ()           frames per second
joint_names        (29,)        str, Unitree's joint order (JOINT_NAMES)
joint_pos          (T, 29)      rad
joint_vel          (T, 29)      rad/s
root_pos           (T, 3)       pelvis position, world frame, m
root_quat          (T, 4)       pelvis orientation, wxyz
root_lin_vel       (T, 3)       world frame, m/s
root_ang_vel       (T, 3)       world frame, rad/s
body_names         (B,)         str, the tracked bodies
body_pos_w         (T, B, 3)    world frame
body_quat_w        (T, B, 4)    wxyz
body_lin_vel_w     (T, B, 3)
body_ang_vel_w     (T, B, 3)
g_inter            (T, 33)      interaction targets, layout :data:`G_INTER_LAYOUT`
difficulty         ()           int rating 1-10, 0 when unrated
text               ()           str instruction or description
source             ()           str provenance (file, generator, dataset)
scene_json         ()           optional: str, the clip's scene (props, room) as JSON
=================  ===========  ==========================================================

``scene_json`` (:meth:`SceneSpec.to_json`) is present only for clips that name a scene; files
without it load with ``scene`` None. Optional keys like it are added within format version 1:
readers ignore keys they do not know (an older reader tracks such a clip on the empty floor),
and the version only changes when a key's meaning or a required key changes.

``g_inter`` holds, in world coordinates, the positions (15) and linear
velocities (15) of root, left wrist, right wrist, left foot and right foot,
then the root angular velocity (3). For human data they come from the scaled
human motion (the paper's global trajectories); for robot-only data from the
robot's own kinematics.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from zerowbc_envs.robots.g1 import INTERACTION_KEYS, JOINT_NAMES
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.utils.atomic import atomic_write
from zerowbc_envs.utils.npz import NpzSizeError, load_npz

FORMAT_VERSION = 1
# Frame rates a motion can have (Hz), and the longest clip (s): outside them a file is wrong, and
# resampling to the control rate would allocate without bound (a 0.001 fps clip of 271 frames
# lasts 75 hours).
FPS_RANGE: tuple[float, float] = (1.0, 1000.0)
MAX_DURATION_S = 3600.0
N_JOINTS = len(JOINT_NAMES)
N_INTER = len(INTERACTION_KEYS)
G_INTER_DIM = 2 * 3 * N_INTER + 3
# Slices of the 33-d g_inter vector.
G_INTER_LAYOUT: dict[str, slice] = {
    "pos": slice(0, 3 * N_INTER),
    "lin_vel": slice(3 * N_INTER, 6 * N_INTER),
    "root_ang_vel": slice(6 * N_INTER, G_INTER_DIM),
}


class MotionFormatError(ValueError):
    """A motion file or array does not follow the documented format."""


def pack_g_inter(pos: np.ndarray, lin_vel: np.ndarray, root_ang_vel: np.ndarray) -> np.ndarray:
    """(T, 5, 3), (T, 5, 3), (T, 3) -> (T, 33)."""
    t = len(pos)
    return np.concatenate((pos.reshape(t, -1), lin_vel.reshape(t, -1), root_ang_vel), axis=-1)


def unpack_g_inter(g_inter: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(..., 33) -> positions (..., 5, 3), velocities (..., 5, 3), root angular velocity (..., 3)."""
    lead = g_inter.shape[:-1]
    return (
        g_inter[..., G_INTER_LAYOUT["pos"]].reshape(*lead, N_INTER, 3),
        g_inter[..., G_INTER_LAYOUT["lin_vel"]].reshape(*lead, N_INTER, 3),
        g_inter[..., G_INTER_LAYOUT["root_ang_vel"]],
    )


_ARRAY_FIELDS = (
    "joint_pos", "joint_vel", "root_pos", "root_quat", "root_lin_vel", "root_ang_vel",
    "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "g_inter",
)


@dataclass
class MotionClip:
    """A G1 reference motion. Arrays are batch-first over frames; see the module docstring."""

    fps: float
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    root_pos: np.ndarray
    root_quat: np.ndarray
    root_lin_vel: np.ndarray
    root_ang_vel: np.ndarray
    body_names: tuple[str, ...]
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray
    body_lin_vel_w: np.ndarray
    body_ang_vel_w: np.ndarray
    g_inter: np.ndarray
    difficulty: int = 0
    text: str = ""
    source: str = ""
    name: str = ""
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)
    scene: SceneSpec | None = None  # the props the motion interacts with (world frame of the clip)

    def __post_init__(self) -> None:
        for key in _ARRAY_FIELDS:
            setattr(self, key, np.asarray(getattr(self, key), dtype=np.float64))
        self.body_names = tuple(str(n) for n in self.body_names)
        self.joint_names = tuple(str(n) for n in self.joint_names)
        self.fps = float(self.fps)
        self.difficulty = int(self.difficulty)
        self.validate()

    @property
    def num_frames(self) -> int:
        return int(self.joint_pos.shape[0])

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps

    def validate(self, origin: str | None = None) -> None:
        """Raise :class:`MotionFormatError` naming the field, the shape found and the shape expected."""
        where = origin or self.name or "<MotionClip>"
        t = self.joint_pos.shape[0] if self.joint_pos.ndim >= 1 else -1
        b = len(self.body_names)
        expected = {
            "joint_pos": (t, N_JOINTS), "joint_vel": (t, N_JOINTS),
            "root_pos": (t, 3), "root_quat": (t, 4), "root_lin_vel": (t, 3), "root_ang_vel": (t, 3),
            "body_pos_w": (t, b, 3), "body_quat_w": (t, b, 4),
            "body_lin_vel_w": (t, b, 3), "body_ang_vel_w": (t, b, 3),
            "g_inter": (t, G_INTER_DIM),
        }
        if not FPS_RANGE[0] <= self.fps <= FPS_RANGE[1]:
            raise MotionFormatError(f"{where}: field 'fps' must be a frame rate of {FPS_RANGE[0]:g}-{FPS_RANGE[1]:g} "
                                    f"Hz, got {self.fps}")
        if t > 1 and (t - 1) / self.fps > MAX_DURATION_S:
            raise MotionFormatError(f"{where}: the clip lasts {(t - 1) / self.fps:.0f} s, more than "
                                    f"{MAX_DURATION_S:.0f} s (cut it into shorter clips)")
        if t < 2:
            raise MotionFormatError(f"{where}: a clip needs at least 2 frames, 'joint_pos' has shape {self.joint_pos.shape}")
        if self.joint_names != JOINT_NAMES:
            raise MotionFormatError(
                f"{where}: field 'joint_names' must list the 29 G1 joints in Unitree's order "
                f"(zerowbc_envs.robots.g1.JOINT_NAMES); reorder the columns with reorder_joints()"
            )
        for key, shape in expected.items():
            value = getattr(self, key)
            if value.shape != shape:
                raise MotionFormatError(
                    f"{where}: field {key!r} has shape {value.shape}, expected {shape} "
                    f"(T={t} frames, {b} bodies)"
                )
            if not np.all(np.isfinite(value)):
                bad = np.argwhere(~np.isfinite(value))[0]
                raise MotionFormatError(f"{where}: field {key!r} has a non-finite value at index {tuple(bad)}")
        for key in ("root_quat", "body_quat_w"):
            norms = np.linalg.norm(getattr(self, key), axis=-1)
            if np.any(np.abs(norms - 1.0) > 1e-3):
                raise MotionFormatError(f"{where}: field {key!r} holds quaternions that are not unit length "
                                        f"(norms {norms.min():.4f}..{norms.max():.4f}); normalize them (wxyz)")
        if not 0 <= self.difficulty <= 10:
            raise MotionFormatError(f"{where}: field 'difficulty' must be 1-10 (0 = unrated), got {self.difficulty}")
        if self.scene is not None and not isinstance(self.scene, SceneSpec):
            raise MotionFormatError(f"{where}: field 'scene' must be a SceneSpec or None, got {type(self.scene).__name__}")

    def body_index(self, name: str) -> int:
        try:
            return self.body_names.index(name)
        except ValueError:
            raise KeyError(f"clip {self.name!r} has no body {name!r}; it has {list(self.body_names)}") from None

    # ------------------------------------------------------------------ io
    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {key: getattr(self, key) for key in _ARRAY_FIELDS}
        arrays.update(
            format_version=np.array(FORMAT_VERSION), fps=np.array(self.fps),
            joint_names=np.array(self.joint_names), body_names=np.array(self.body_names),
            difficulty=np.array(self.difficulty), text=np.array(self.text), source=np.array(self.source),
        )
        if self.scene is not None:
            arrays["scene_json"] = np.array(self.scene.to_json())
        return arrays

    def save(self, path: str | os.PathLike) -> Path:
        """Write the clip atomically (temporary file in the same folder, then rename)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"motion clips are saved as .npz, got {path}")
        arrays = self.to_arrays()
        return atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike) -> MotionClip:
        """Read a clip written by :meth:`save`, with errors that name the file and the field."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"motion file not found: {path}")
        try:
            arrays = load_npz(path)
        except NpzSizeError as error:
            raise MotionFormatError(f"{path}: {error}") from None
        except (OSError, ValueError) as error:
            raise MotionFormatError(f"{path}: not a readable .npz motion file ({error})") from None
        version = int(arrays.get("format_version", -1))
        if version != FORMAT_VERSION:
            raise MotionFormatError(
                f"{path}: format_version {version} is not {FORMAT_VERSION}; for BeyondMimic/mjlab, CSV or GMR "
                f"files use zerowbc_envs.motion.formats.load_motion(path)"
            )
        required = set(_ARRAY_FIELDS) | {"fps", "joint_names", "body_names"}
        missing = sorted(required - set(arrays))
        if missing:
            raise MotionFormatError(f"{path}: missing fields {missing}")
        for key in _ARRAY_FIELDS:
            if not np.issubdtype(arrays[key].dtype, np.number):
                raise MotionFormatError(f"{path}: field {key!r} has dtype {arrays[key].dtype}, expected floats")
        clip = cls(
            fps=float(arrays["fps"]), body_names=tuple(arrays["body_names"].tolist()),
            joint_names=tuple(arrays["joint_names"].tolist()),
            difficulty=int(arrays.get("difficulty", 0)), text=str(arrays.get("text", "")),
            source=str(arrays.get("source", "")), name=str(path),  # errors name the file
            scene=_read_scene(arrays, path), **{key: arrays[key] for key in _ARRAY_FIELDS},
        )
        clip.name = clip_name(path)
        return clip


def _read_scene(arrays: dict[str, np.ndarray], path: Path) -> SceneSpec | None:
    if "scene_json" not in arrays:
        return None
    value = arrays["scene_json"]
    if value.shape != () or value.dtype.kind != "U":
        raise MotionFormatError(f"{path}: field 'scene_json' must be one string, got dtype {value.dtype} "
                                f"shape {value.shape}")
    try:
        return SceneSpec.from_json(str(value))
    except ValueError as error:
        raise MotionFormatError(f"{path}: field 'scene_json': {error}") from None


def clip_name(path: Path) -> str:
    """A clip's name from its file: the stem, with bytes that are not UTF-8 (a file name from another
    system) shown as U+FFFD, so that plots, JSON and markdown can always write it."""
    return os.fsencode(path.stem).decode("utf-8", errors="replace")


def reorder_joints(values: np.ndarray, names: list[str] | tuple[str, ...]) -> np.ndarray:
    """Reorder the last axis of ``values`` from ``names`` into JOINT_NAMES order."""
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in JOINT_NAMES if name not in index]
    if missing:
        raise MotionFormatError(f"joint names lack {missing}; expected the 29 G1 joints")
    return np.asarray(values)[..., [index[name] for name in JOINT_NAMES]]


def field_names() -> tuple[str, ...]:
    return tuple(f.name for f in fields(MotionClip))


_VELOCITY_FIELDS = ("joint_vel", "root_lin_vel", "root_ang_vel", "body_lin_vel_w", "body_ang_vel_w")


def hold_last_frame(clip: MotionClip, seconds: float) -> MotionClip:
    """``clip`` followed by its last pose held still for ``seconds`` (all velocities zero there), e.g.
    so that a tracker stays seated or settles after a generated motion ends."""
    if not (np.isfinite(seconds) and 0 <= seconds <= MAX_DURATION_S):
        raise ValueError(f"hold seconds must be in [0, {MAX_DURATION_S}], got {seconds}")
    extra = int(round(seconds * clip.fps))
    if extra == 0:
        return clip
    arrays = {}
    for key in _ARRAY_FIELDS:
        value = getattr(clip, key)
        tail = np.repeat(value[-1:], extra, axis=0)
        if key in _VELOCITY_FIELDS:
            tail[:] = 0.0
        if key == "g_inter":
            tail[:, G_INTER_LAYOUT["lin_vel"]] = 0.0
            tail[:, G_INTER_LAYOUT["root_ang_vel"]] = 0.0
        arrays[key] = np.concatenate((value, tail), axis=0)
    return replace(clip, **arrays)
