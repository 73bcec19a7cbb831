"""Scripted poses, scene clips and contact-force readers shared by the scene tests."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.robots import g1, g1_data
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.scene.props import PropSpec

JOINTS = g1.JOINT_NAMES
SEAT_HEIGHT = 0.42  # the sofa's documented 0.40-0.44 m
GRAVITY = 9.81


def with_joints(**angles: float) -> np.ndarray:
    """The default pose with some joints changed, both sides: ``with_joints(hip_pitch=-1.6)``."""
    q = g1_data.default_joint_pos().copy()
    for joint, angle in angles.items():
        for side in ("left", "right"):
            q[JOINTS.index(f"{side}_{joint}_joint")] = angle
    return q


def seated_pose() -> np.ndarray:
    """Sitting: thighs about level (hip pitch -1.6 rad), shins down (knees 1.5 rad), feet flat."""
    return with_joints(hip_pitch=-1.6, knee=1.5, ankle_pitch=0.0)


def lowest_point(model: mujoco.MjModel, joint_pos: np.ndarray, bodies: tuple[str, ...], root_z: float = 1.0) -> float:
    """Height of the lowest colliding geom point of ``bodies`` with the pelvis at ``root_z`` (upright, origin)."""
    data = mujoco.MjData(model)
    idx = g1.G1Indices.from_model(model)
    data.qpos[idx.root_qpos] = (0.0, 0.0, root_z, 1.0, 0.0, 0.0, 0.0)
    data.qpos[idx.joint_qpos] = joint_pos
    mujoco.mj_kinematics(model, data)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in ids and model.geom_contype[g]]
    return min(g1._lowest_point_z(model, data, g) for g in geoms)


def still_clip(joint_pos: np.ndarray, root_pos, name: str, scene: SceneSpec | None = None,
               frames: int = 150) -> MotionClip:
    """A clip holding one pose (upright, facing +x) for ``frames`` frames at 50 fps."""
    clip = clip_from_joint_angles(50.0, np.tile(joint_pos, (frames, 1)), np.tile(root_pos, (frames, 1)),
                                  np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)), name=name)
    return dataclasses.replace(clip, scene=scene)


def sofa(x: float, seat_height: float = SEAT_HEIGHT) -> PropSpec:
    return PropSpec("sofa", x=x, size=(0.9, 1.8, 0.85), seat_height=seat_height, color="blue")


def robot_body_ids(model: mujoco.MjModel) -> set[int]:
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    return {b for b in range(model.nbody) if model.body_rootid[b] == root}


def body_ids(model: mujoco.MjModel, names) -> set[int]:
    return {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names}


def force_between(model: mujoco.MjModel, data: mujoco.MjData, on: set[int], by: set[int]) -> np.ndarray:
    """World-frame contact force (3,) that bodies ``by`` exert on bodies ``on`` (a consistent forward pass)."""
    total = np.zeros(3)
    wrench = np.zeros(6)
    for i, contact in enumerate(data.contact[:data.ncon]):
        b1, b2 = (int(model.geom_bodyid[g]) for g in contact.geom)
        if (b1 in by and b2 in on) or (b1 in on and b2 in by):
            mujoco.mj_contactForce(model, data, i, wrench)
            force = contact.frame.reshape(3, 3).T @ wrench[:3]  # on geom2, along the normal from geom1
            total += force if b2 in on else -force
    return total
