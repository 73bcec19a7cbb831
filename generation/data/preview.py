"""A dataset sample seen from outside: the human's SMPL skeleton in its scene, and the sample's files.

:func:`render_third_person` draws the skeleton (forward kinematics of the neutral SMPL body) as
capsules added to the rendered scene at a few frames of the motion, the pelvis path as dots on
the floor and the chest camera as a small sphere, seen from above and behind the start. The CLI
writes one sample of a built dataset for a README:

    python -m generation.data.preview DATASET_DIR [--id ego_interaction-000002] [--out docs/dataset_sample]

giving ``ego.png`` (the egocentric image), ``third_person.png`` and ``sample.json`` (id, task,
instruction, paraphrases, scene).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from generation.data.camera import ChestCamera
from generation.data.render import EgoRenderer
from generation.data.samples import encode_png, start_pose
from generation.data.scene import Pose2D
from generation.data.scene_props import StagedScene, place, staged_from_dict
from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion, forward_kinematics, rotate_world
from zerowbc_envs.scene.layout import ROOM_HALF_EXTENT, look_quat
from zerowbc_envs.utils.atomic import atomic_write_bytes, atomic_write_text

BONE_RADIUS = 0.03
BONE_RGBA = (0.95, 0.75, 0.55, 1.0)
PATH_RGBA = (1.0, 1.0, 1.0, 1.0)
CAMERA_RGBA = (0.1, 0.9, 0.9, 1.0)
THIRD_PERSON_SIZE = (480, 640)


def move_motion(motion: SMPLMotion, origin: Pose2D) -> SMPLMotion:
    """A start-frame motion put into the world at ``origin`` (the inverse of ``samples.to_start_frame``)."""
    c, s = math.cos(origin.yaw), math.sin(origin.yaw)
    moved = rotate_world(motion, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    moved.trans = moved.trans + np.array([origin.x, origin.y, 0.0])
    return moved


def record_world(record: dict[str, Any]) -> tuple[StagedScene, SMPLMotion, ChestCamera | None, Pose2D]:
    """A dataset record's scene, motion and camera in the room's frame, and the start pose there."""
    scene = json.loads(record["scene"])
    origin = Pose2D(**scene["world_from_start"])
    staged = place(staged_from_dict(scene), origin)
    motion = SMPLMotion(fps=float(record["fps"]), pose=np.asarray(record["pose"], dtype=np.float64),
                        trans=np.asarray(record["trans"], dtype=np.float64), text=record["instruction"])
    camera = None if scene.get("camera") is None else ChestCamera(**scene["camera"])
    return staged, move_motion(motion, origin), camera, origin


def _add_capsule(scene: mujoco.MjvScene, a: np.ndarray, b: np.ndarray, radius: float, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        raise ValueError("too many geoms for the scene")
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                        np.asarray(rgba, dtype=np.float32))
    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, a, b)
    scene.ngeom += 1


def _add_sphere(scene: mujoco.MjvScene, centre: np.ndarray, radius: float, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        raise ValueError("too many geoms for the scene")
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, radius),
                        np.asarray(centre, dtype=float), np.eye(3).ravel(), np.asarray(rgba, dtype=np.float32))
    scene.ngeom += 1


def skeleton_drawer(joints: np.ndarray, frames: list[int], path: np.ndarray | None = None,
                    camera_point: np.ndarray | None = None):
    """A callback for :meth:`EgoRenderer.render` drawing ``joints`` (T, 22, 3) at ``frames`` (older frames
    fainter), the pelvis ``path`` (N, 3) as dots and the chest camera as a sphere."""

    def draw(scene: mujoco.MjvScene) -> None:
        for k, frame in enumerate(frames):
            shade = 0.45 + 0.55 * (k + 1) / len(frames)
            rgba = (BONE_RGBA[0] * shade, BONE_RGBA[1] * shade, BONE_RGBA[2] * shade, 1.0)
            for joint in range(1, skeleton.NUM_POSED_JOINTS):
                _add_capsule(scene, joints[frame, skeleton.PARENTS[joint]], joints[frame, joint], BONE_RADIUS, rgba)
            _add_sphere(scene, joints[frame, skeleton.index("head")] + np.array([0, 0, 0.08]), 0.09, rgba)
        if path is not None:
            for point in path:
                _add_sphere(scene, (point[0], point[1], 0.02), 0.025, PATH_RGBA)
        if camera_point is not None:
            _add_sphere(scene, camera_point, 0.05, CAMERA_RGBA)

    return draw


def third_person_pose(points: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
    """A camera position (3,) and orientation (4,) behind-left of ``heading``, above, seeing ``points`` (N, 2)."""
    centre = points.mean(axis=0)
    extent = float(np.max(np.linalg.norm(points - centre, axis=1))) + 1.0
    yaw = heading + 1.0  # from behind and to the side, so the path is seen across
    distance = max(4.0, 1.5 * extent)
    height = 3.4
    xy = centre - distance * np.array([math.cos(yaw), math.sin(yaw)])
    limit = np.array(ROOM_HALF_EXTENT) - 0.2  # stay inside the walls
    xy = np.clip(xy, -limit, limit)
    ground = float(np.linalg.norm(centre - xy))
    look_yaw = math.atan2(centre[1] - xy[1], centre[0] - xy[0])
    return np.array([xy[0], xy[1], height]), look_quat(look_yaw, math.atan2(height - 0.4, ground))


def render_third_person(renderer: EgoRenderer, staged: StagedScene, motion: SMPLMotion,
                        camera: ChestCamera | None = None, ghosts: int = 4) -> np.ndarray:
    """RGB (H, W, 3) of the world-frame ``motion`` in ``staged`` (world) at ``ghosts`` frames from start to end."""
    joints, _ = forward_kinematics(motion)
    frames = sorted({int(round(f)) for f in np.linspace(0, motion.num_frames - 1, ghosts)})
    path = joints[:: max(1, int(motion.fps // 3)), 0]
    start = start_pose(motion)
    camera_point = None if camera is None else camera.world_pose(start.x, start.y, start.yaw)[0]
    points = np.concatenate((joints[:, 0, :2], [[p.x, p.y] for p in staged.spec.props]), axis=0)
    pos, quat = third_person_pose(points, start.yaw)
    view = renderer.render(staged.spec, pos, quat, 60.0, extra=skeleton_drawer(joints, frames, path, camera_point))
    return view.rgb


def write_preview(dataset_dir: Path, out_dir: Path, sample: str | None = None) -> Path:
    """Write ego.png, third_person.png and sample.json of one image sample of a built dataset."""
    import datasets

    files = sorted(str(p) for p in (dataset_dir / "data").glob("*.parquet"))
    if not files:
        raise ValueError(f"{dataset_dir} holds no dataset (no data/*.parquet)")
    # A throwaway cache: the shared one keys on paths, and a rebuilt folder would read as the old build.
    with tempfile.TemporaryDirectory() as cache:
        table = datasets.load_dataset("parquet", data_files=files, split="train", cache_dir=cache, keep_in_memory=True)
    ids = table["id"]
    if sample is None:
        candidates = [i for i, r in enumerate(table.select_columns(["source", "task"])) if
                      r["source"] == "ego_interaction" and r["task"] == "sit"] or \
                     [i for i, r in enumerate(table.select_columns(["image"])) if r["image"] is not None]
        if not candidates:
            raise ValueError(f"{dataset_dir} has no sample with an image")
        row = candidates[0]
    elif sample in ids:
        row = ids.index(sample)
    else:
        raise ValueError(f"no sample {sample!r} in {dataset_dir}")
    record = table[row]
    if record["image"] is None:
        raise ValueError(f"sample {record['id']} has no image (text_only)")
    staged, motion, camera, _ = record_world(record)
    renderer = EgoRenderer(THIRD_PERSON_SIZE)
    try:
        third = render_third_person(renderer, staged, motion, camera)
    finally:
        renderer.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out_dir / "ego.png", encode_png(np.asarray(record["image"].convert("RGB"))))
    atomic_write_bytes(out_dir / "third_person.png", encode_png(third))
    summary = {key: record[key] for key in ("id", "source", "split", "task", "object_kind", "instruction",
                                            "paraphrases", "num_frames", "fps")}
    summary["target_fraction"] = round(float(record["target_fraction"]), 5)
    summary["scene"] = json.loads(record["scene"])
    atomic_write_text(out_dir / "sample.json", json.dumps(summary, indent=1) + "\n")
    return out_dir


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m generation.data.preview", description=__doc__.splitlines()[0])
    parser.add_argument("dataset_dir", type=Path)
    parser.add_argument("--id", default=None, help="sample id (default: the first sofa-sitting sample)")
    parser.add_argument("--out", type=Path, default=Path("docs/dataset_sample"))
    args = parser.parse_args(argv)
    try:
        out = write_preview(args.dataset_dir, args.out, args.id)
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote ego.png, third_person.png and sample.json to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
