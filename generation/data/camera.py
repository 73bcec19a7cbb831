"""The human's chest camera: the G1's chest camera pose, its per-sample variation, and projection.

The human demonstrator wears the camera where the robot carries it (the paper aligns the two), so
the nominal height, forward offset and pitch are read from the G1 model standing in its default
pose (:func:`nominal_chest_camera`), not typed in. Per sample the height varies by +-5 cm and the
pitch by +-20 degrees around the nominal (the paper's dataset appendix), uniformly.

Conventions: Z-up world, yaw about +z (0 faces +x), pitch positive looking down. MuJoCo cameras
look along their -z with +y up; ``fovy`` is the vertical field of view in degrees, and the
horizontal one follows from the image aspect (square pixels).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.scene.layout import look_quat

HEIGHT_VARIATION = 0.05  # m, +- around the nominal
PITCH_VARIATION = math.radians(20.0)  # rad, +- around the nominal


@dataclass(frozen=True)
class ChestCamera:
    """A chest camera relative to the person's pelvis on the floor: metres and radians.

    height: above the floor; forward: ahead of the pelvis along the heading; pitch: down from
    horizontal; fovy: vertical field of view (degrees).
    """

    height: float
    forward: float
    pitch: float
    fovy: float = 70.0

    def __post_init__(self) -> None:
        if not (0.3 < self.height < 2.5 and -0.5 < self.forward < 0.5 and abs(self.pitch) < math.pi / 2
                and 10.0 <= self.fovy <= 150.0):
            raise ValueError(f"implausible chest camera {self}")

    def sample(self, rng: np.random.Generator) -> ChestCamera:
        """This camera with the paper's viewpoint variation (height +-5 cm, pitch +-20 degrees)."""
        return ChestCamera(height=self.height + float(rng.uniform(-HEIGHT_VARIATION, HEIGHT_VARIATION)),
                           forward=self.forward, pitch=self.pitch + float(rng.uniform(-PITCH_VARIATION, PITCH_VARIATION)),
                           fovy=self.fovy)

    def world_pose(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Camera position (3,) and wxyz orientation (4,) for a person whose pelvis stands at (x, y) facing yaw."""
        pos = np.array([x + self.forward * math.cos(yaw), y + self.forward * math.sin(yaw), self.height])
        return pos, look_quat(yaw, self.pitch)


@functools.lru_cache(maxsize=1)
def nominal_chest_camera() -> ChestCamera:
    """The G1 chest camera's pose with the robot standing in its default pose on the floor."""
    from zerowbc_envs.robots.g1 import CHEST_CAMERA, G1Indices, build_g1_model, standing_root_height
    from zerowbc_envs.robots.g1_data import default_joint_pos

    model = build_g1_model()
    joint_pos = default_joint_pos()
    indices = G1Indices.from_model(model)
    data = mujoco.MjData(model)
    data.qpos[indices.root_qpos] = (0.0, 0.0, standing_root_height(model, joint_pos), 1.0, 0.0, 0.0, 0.0)
    data.qpos[indices.joint_qpos] = joint_pos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)  # camera poses are computed here, not in mj_kinematics
    cam = model.camera(CHEST_CAMERA).id
    pelvis = data.qpos[indices.root_qpos[:3]]
    axes = data.cam_xmat[cam].reshape(3, 3)
    look = -axes[:, 2]  # the camera looks along its -z
    return ChestCamera(height=float(data.cam_xpos[cam, 2]), forward=float(data.cam_xpos[cam, 0] - pelvis[0]),
                       pitch=float(math.asin(-look[2])), fovy=float(model.cam_fovy[cam]))


def intrinsics(size: tuple[int, int], fovy: float) -> np.ndarray:
    """(3, 3) pinhole matrix K of an image ``size`` = (height, width) with vertical field of view ``fovy`` (deg).

    Pixel (u, v) = (column, row), origin at the top-left corner of the top-left pixel.
    """
    height, width = size
    f = 0.5 * height / math.tan(math.radians(fovy) / 2)
    return np.array([[f, 0.0, 0.5 * width], [0.0, f, 0.5 * height], [0.0, 0.0, 1.0]])


def project(points: np.ndarray, cam_pos: np.ndarray, cam_quat: np.ndarray, size: tuple[int, int],
            fovy: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) as (u, v) of world ``points`` (N, 3), and their depth (N,) along the view.

    A point behind the camera has depth <= 0 (its pixel coordinates are then meaningless).
    """
    axes = np.zeros(9)
    mujoco.mju_quat2Mat(axes, np.asarray(cam_quat, dtype=float))
    axes = axes.reshape(3, 3)  # columns: camera x (right), y (up), z (backwards) in the world
    rel = (np.asarray(points, dtype=float).reshape(-1, 3) - cam_pos) @ axes
    depth = -rel[:, 2]
    k = intrinsics(size, fovy)
    safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
    u = k[0, 2] + k[0, 0] * rel[:, 0] / safe
    v = k[1, 2] - k[1, 1] * rel[:, 1] / safe  # image rows grow downwards, camera y upwards
    return np.stack((u, v), axis=-1), depth


def in_frame(pixels: np.ndarray, depth: np.ndarray, size: tuple[int, int], margin: float = 0.0) -> np.ndarray:
    """Whether projected points (N,) lie in front of the camera and inside the image, ``margin`` (fraction) in."""
    height, width = size
    u, v = pixels[:, 0], pixels[:, 1]
    return ((depth > 0) & (u >= margin * width) & (u <= (1 - margin) * width)
            & (v >= margin * height) & (v <= (1 - margin) * height))
