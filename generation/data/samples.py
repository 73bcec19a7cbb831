"""One sample of the synthetic egocentric dataset: scene -> human motion -> first image -> instruction.

A sample is fixed by (seed, stream, index): its generator is seeded from those three numbers
alone, so it is the same whichever worker builds it and in whatever order. Streams:

- ``ego_interaction``: the paper's four interaction tasks (obstacle avoidance, ball kicking, sofa
  sitting, box moving), with the egocentric image;
- ``zero_shot``: chair navigation and chair sitting, the held-out category (its own split only);
- ``ego_general``: daily activities (standing, arm raises, waves, turning on the spot, walking to a
  marker or a prop) with the image;
- ``text_only``: motions with text and no image (HumanML3D's role).

A sample's motion, layout and props are expressed in its start frame: the person's pelvis starts
at the origin facing +x (:func:`to_start_frame`), and the image is taken from that pose, with the
chest camera's per-sample height and pitch.

Every image sample is checked before it is kept, else drawn again from its own generator: the
task's prop projects inside the frame and covers at least :data:`MIN_TARGET_FRACTION` of it
(segmentation), the image is not blank, and no chair is seen outside the zero-shot stream.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from generation.data.camera import ChestCamera, in_frame, project
from generation.data.procedural import ProceduralMotion, generate_with_info
from generation.data.scene import Pose2D, Scene, sample_scene
from generation.data.scene_props import StagedScene, express, stage, staged_to_dict
from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.utils import rotations as rot

# Streams: their code in the per-sample seed, the dataset source they belong to, and their tasks as
# (task, prop kind or None for any of the task's non-chair kinds); sample i takes entry i % len.
STREAM_CODES = {"ego_interaction": 1, "ego_general": 2, "text_only": 3, "zero_shot": 4}
STREAM_SOURCE = {"ego_interaction": "ego_interaction", "zero_shot": "ego_interaction", "ego_general": "ego_general",
                 "text_only": "text_only"}
STREAM_TASKS: dict[str, tuple[tuple[str, str | None], ...]] = {
    "ego_interaction": (("avoid_obstacle", "obstacle"), ("kick_ball", "ball"), ("sit", "sofa"), ("carry_box", "box")),
    "zero_shot": (("navigate", "chair"), ("sit", "chair")),
    "ego_general": (("idle", "none"), ("arm_raise", "none"), ("wave", "none"), ("turn_in_place", "none"),
                    ("navigate", None)),
    "text_only": (("idle", "none"), ("arm_raise", "none"), ("wave", "none"), ("turn_in_place", "none"),
                  ("navigate", "none"), ("kick_ball", "ball"), ("sit", "sofa")),
}
GENERAL_NAVIGATION_KINDS = ("none", "sofa", "box", "ball")
DISTRACTORS = {"ego_interaction": (0, 2), "zero_shot": (0, 2), "ego_general": (1, 3)}  # inclusive ranges
HELD_OUT_KIND = "chair"
# The task prop must cover this share of the image (the real-world protocol: the target is in the
# first view). A size-5 football 4 m away covers only about 0.1% of a 70-degree view, so kicks with
# an image put the ball 1.3-1.7 m ahead (:func:`ball_within_sight`), where it covers 0.5% or more.
MIN_TARGET_FRACTION: dict[str, float] = {}
DEFAULT_MIN_TARGET_FRACTION = 0.005
BALL_DISTANCE = (1.3, 1.7)
FRAME_MARGIN = 0.03  # the prop's centre projects at least this share of the frame inside its border
MIN_IMAGE_STD = 8.0  # grey levels: below, the view is blank (a bare floor)
MAX_ATTEMPTS = 30


def ball_within_sight(scene: Scene, rng: np.random.Generator) -> Scene:
    """``scene`` with its ball moved along the same bearing to :data:`BALL_DISTANCE` from the start."""
    offset = scene.object_pose.xy - scene.start.xy
    bearing = math.atan2(offset[1], offset[0])
    distance = float(rng.uniform(*BALL_DISTANCE))
    x, y = scene.start.xy + distance * np.array([math.cos(bearing), math.sin(bearing)])
    return replace(scene, object_pose=Pose2D(float(x), float(y), scene.object_pose.yaw))


def sample_rng(seed: int, stream: str, index: int) -> np.random.Generator:
    """The generator of sample ``index`` of ``stream``: a function of the three numbers only."""
    return np.random.default_rng([int(seed), STREAM_CODES[stream], int(index)])


def sample_id(stream: str, index: int) -> str:
    return f"{stream}-{index:06d}"


def task_of(stream: str, index: int, rng: np.random.Generator) -> tuple[str, str]:
    task, kind = STREAM_TASKS[stream][index % len(STREAM_TASKS[stream])]
    if kind is None:
        kind = GENERAL_NAVIGATION_KINDS[int(rng.integers(len(GENERAL_NAVIGATION_KINDS)))]
    return task, kind


# ---------------------------------------------------------------------------- start frame
def start_pose(motion: SMPLMotion) -> Pose2D:
    """Frame 0's pelvis joint position (x, y) and heading (the body's forward, +z in SMPL, on the floor)."""
    root = rot.quat_to_matrix(rot.axis_angle_to_quat(motion.pose[0, :3]))
    forward = root @ np.array([0.0, 0.0, 1.0])
    pelvis = motion.trans[0] + skeleton.REST_OFFSETS[0]
    return Pose2D(float(pelvis[0]), float(pelvis[1]), math.atan2(forward[1], forward[0]))


def to_start_frame(motion: SMPLMotion, origin: Pose2D) -> SMPLMotion:
    """``motion`` (Z-up world) moved so that the pose ``origin`` becomes the origin facing +x.

    The global orientation turns by -yaw about z and the pelvis joint (trans + the rest pelvis
    offset J0, about which SMPL rotates) moves with it, as :func:`generation.smpl.motion.rotate_world`
    does; only the root's rotations are converted (rotate_world converts all 22 joints').
    """
    turn = rot.yaw_quat(np.array(-origin.yaw))
    pose = motion.pose.copy()
    pose[:, :3] = rot.quat_to_axis_angle(rot.quat_mul(turn, rot.axis_angle_to_quat(motion.pose[:, :3])))
    j0 = skeleton.REST_OFFSETS[0]
    pelvis = rot.rotate_z(motion.trans + j0, np.array(-origin.yaw))
    shift = rot.rotate_z(np.array([origin.x, origin.y, 0.0]), np.array(-origin.yaw))
    return replace(motion, pose=pose, trans=pelvis - shift - j0)


# ---------------------------------------------------------------------------- checks
def prop_centre(staged: StagedScene, index: int) -> np.ndarray:
    """World point (3,) at the middle of prop ``index``'s bounding box."""
    prop = staged.spec.props[index]
    return np.array([prop.x, prop.y, 0.5 * prop.size[2]])


def target_in_frame(staged: StagedScene, camera: ChestCamera, pose: Pose2D, size: tuple[int, int]) -> bool:
    """Whether the task prop's centre projects inside the image (with :data:`FRAME_MARGIN`); True without one."""
    index = staged.index("target")
    if index is None:
        return True
    pos, quat = camera.world_pose(pose.x, pose.y, pose.yaw)
    pixels, depth = project(prop_centre(staged, index)[None], pos, quat, size, camera.fovy)
    return bool(in_frame(pixels, depth, size, FRAME_MARGIN)[0])


def min_target_fraction(kind: str) -> float:
    return MIN_TARGET_FRACTION.get(kind, DEFAULT_MIN_TARGET_FRACTION)


@dataclass
class SampleOptions:
    """What every sample of a build shares."""

    seed: int
    image_size: tuple[int, int]
    camera: ChestCamera  # the nominal chest camera (the G1's)
    retarget_dir: Path | None = None  # write the retargeted G1 clip here when set


# ---------------------------------------------------------------------------- the sample
def make_sample(stream: str, index: int, options: SampleOptions, renderer: Any = None,
                retargeter: Any = None) -> dict[str, Any]:
    """The record of sample ``index`` of ``stream`` (see :mod:`generation.data.features` for the fields).

    ``renderer``: an :class:`~generation.data.render.EgoRenderer` of ``options.image_size`` (image
    streams); ``retargeter``: a :class:`~generation.retarget.ik.Retargeter` (when retargeting).
    """
    rng = sample_rng(options.seed, stream, index)
    with_image = stream != "text_only"
    if with_image and renderer is None:
        raise ValueError(f"stream {stream!r} needs a renderer")
    for _attempt in range(MAX_ATTEMPTS):
        task, kind = task_of(stream, index, rng)
        scene = sample_scene(task, rng, object_kind=kind)
        if with_image and task == "kick_ball":
            scene = ball_within_sight(scene, rng)
        if not with_image:
            staged, camera = StagedScene(scene, SceneSpec(), ()), None
        else:
            low, high = DISTRACTORS[stream]
            staged = stage(scene, rng, distractors=int(rng.integers(low, high + 1)))
            camera = options.camera.sample(rng)
            if not target_in_frame(staged, camera, scene.start, options.image_size):
                continue
        try:
            generated = generate_with_info(scene, rng)
        except ValueError:  # a layout too long for the 15 s limit: draw another
            continue
        origin = start_pose(generated.motion)
        record = checked_view(stream, staged, camera, origin, renderer)
        if record is not None:
            break
    else:
        raise RuntimeError(f"{sample_id(stream, index)}: no valid sample in {MAX_ATTEMPTS} draws")
    return _finish(stream, index, generated, staged, camera, origin, record, options, retargeter)


def checked_view(stream: str, staged: StagedScene, camera: ChestCamera | None, origin: Pose2D,
            renderer: Any) -> dict[str, Any] | None:
    """Image fields of a sample whose view passes the checks (None when it fails; text-only: no image)."""
    if camera is None:
        return {"image": None, "target_fraction": 0.0, "chair_fraction": 0.0}
    target = staged.index("target")
    chairs = [i for i, kind in enumerate(staged.kinds()) if kind == HELD_OUT_KIND]
    # Segmentation (a second render) only where there is something to measure.
    view = renderer.render_camera(staged.spec, camera, origin.x, origin.y, origin.yaw,
                                  segmentation=target is not None or bool(chairs))
    target_fraction = 0.0 if target is None else view.prop_fraction(target)
    chair_fraction = float(np.isin(view.segmentation, chairs).mean()) if chairs else 0.0
    if target is not None and target_fraction < min_target_fraction(staged.spec.props[target].kind):
        return None
    if float(view.rgb.std()) < MIN_IMAGE_STD:
        return None
    if stream != "zero_shot" and chair_fraction > 0:
        return None
    return {"image": {"bytes": encode_png(view.rgb), "path": None}, "target_fraction": target_fraction,
            "chair_fraction": chair_fraction}


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 image: no row filter, zlib level 2 (lossless, deterministic).

    Written here rather than by Pillow: rendered views are flat-shaded, so unfiltered rows compress
    as well, and skipping Pillow's adaptive filtering takes 3 ms instead of 8 ms at 240x320 (28 kB
    against 35 kB).
    """
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {rgb.shape}")
    height, width, _ = rgb.shape
    rows = np.concatenate((np.zeros((height, 1), dtype=np.uint8), rgb.reshape(height, 3 * width)), axis=1)
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8-bit RGB, no interlace
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(rows.tobytes(), 2)) \
        + _chunk(b"IEND", b"")


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _finish(stream: str, index: int, generated: ProceduralMotion, staged: StagedScene, camera: ChestCamera | None,
            origin: Pose2D, record: dict[str, Any], options: SampleOptions, retargeter: Any) -> dict[str, Any]:
    motion = to_start_frame(generated.motion, origin)
    local = express(staged, origin)
    scene_json = staged_to_dict(local)
    if camera is None:
        del scene_json["room"]  # no image, no room
    scene_json.update(world_from_start={"x": origin.x, "y": origin.y, "yaw": origin.yaw},
                      camera=None if camera is None else {"height": camera.height, "forward": camera.forward,
                                                          "pitch": camera.pitch, "fovy": camera.fovy},
                      events=generated.events)
    sid = sample_id(stream, index)
    motion.name = sid
    out: dict[str, Any] = {
        "id": sid, "source": STREAM_SOURCE[stream], "task": staged.scene.task, "object_kind": staged.scene.object_kind,
        "instruction": motion.text, "paraphrases": list(motion.texts), **record,
        "fps": float(motion.fps), "num_frames": motion.num_frames,
        "pose": motion.pose.astype(np.float32), "trans": motion.trans.astype(np.float32),
        "scene": json.dumps(scene_json, sort_keys=True),
    }
    if options.retarget_dir is not None:
        out.update(_retarget(motion, sid, options.retarget_dir, retargeter))
    return out


def _retarget(motion: SMPLMotion, sid: str, folder: Path, retargeter: Any) -> dict[str, Any]:
    """The G1 clip of the (start-frame) motion, written beside the shards; its g_inter goes in the record."""
    clip = retargeter.retarget(motion).clip
    clip.name = sid
    relative = Path("clips") / f"{sid}.npz"
    clip.save(folder / relative)
    return {"g1_clip": relative.as_posix(), "g1_fps": float(clip.fps), "g1_g_inter": clip.g_inter.astype(np.float32)}
