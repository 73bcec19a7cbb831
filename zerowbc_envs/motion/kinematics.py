"""From joint angles and a root trajectory to a full :class:`MotionClip`, by G1 forward kinematics.

Every reader and generator goes through :func:`clip_from_joint_angles`, so the
body quantities of a clip always come from *this* project's G1 model, whatever
simulator or body order the source file used.

Velocities:

- joint and root velocities are central finite differences of the positions
  (``np.gradient``: second order inside, first order at the two end frames);
  the root angular velocity is the world-frame rotation rate of the central
  quaternion difference (:func:`angular_velocity_from_quats`);
- body velocities are the *exact* rigid-body velocities of that generalized
  velocity, ``v_body = J(q) qdot``, from ``mj_comVel``. We prefer this to
  differencing FK positions because it is the very quantity the environment's
  ``framelinvel`` / ``frameangvel`` sensors report, it stays consistent with the
  clip's own ``joint_vel`` (which the policy observes), and it needs no
  quaternion differencing per body (a constant-rate rotation of the root gives
  ``omega x r`` exactly, not a chord approximation).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.motion.clip import FPS_RANGE, G_INTER_DIM, N_JOINTS, MotionClip, MotionFormatError, pack_g_inter
from zerowbc_envs.robots.g1 import INTERACTION_BODIES, JOINT_NAMES, TRACKED_BODIES, G1Indices, build_g1_model
from zerowbc_envs.utils.rotations import (
    angular_velocity_from_quats,
    quat_continuous,
    quat_normalize,
    quat_rotate_inverse,
)

# Input quaternions may be off unit length by this much (float32 files); they are renormalized.
QUAT_NORM_TOL = 1e-3
# Joint angles may overshoot the model's limits by this much (rad): other models' limits and
# retargeting round-off differ a little, degrees or a scrambled order differ a lot.
JOINT_RANGE_MARGIN = 0.5


@functools.lru_cache(maxsize=1)
def default_model() -> mujoco.MjModel:
    """The built-in G1, compiled once per process. Shared: treat it as read-only."""
    return build_g1_model()


@functools.lru_cache(maxsize=8)
def _indices(model: mujoco.MjModel) -> G1Indices:
    return G1Indices.from_model(model)


def body_ids(model: mujoco.MjModel, names: tuple[str, ...] | list[str]) -> np.ndarray:
    """Body ids of ``names``, with an error naming the missing body."""
    ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in names], dtype=int)
    if np.any(ids < 0):
        raise KeyError(f"model has no body {names[int(np.argmax(ids < 0))]!r}")
    return ids


@dataclass(frozen=True)
class BodyStates:
    """World-frame poses and velocities of a set of bodies over T frames (B bodies)."""

    pos_w: np.ndarray  # (T, B, 3) body frame origin
    quat_w: np.ndarray  # (T, B, 4) wxyz
    lin_vel_w: np.ndarray  # (T, B, 3) velocity of the body frame origin
    ang_vel_w: np.ndarray  # (T, B, 3)


def generalized_coordinates(
    model: mujoco.MjModel, joint_pos: np.ndarray, root_pos: np.ndarray, root_quat: np.ndarray,
    joint_vel: np.ndarray, root_lin_vel: np.ndarray, root_ang_vel: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(T, nq) qpos and (T, nv) qvel of the G1 from world-frame root quantities.

    MuJoCo's free joint takes the linear velocity in the world frame but the angular
    velocity in the body frame, hence the rotation of ``root_ang_vel``.
    """
    idx = _indices(model)
    t = len(joint_pos)
    qpos = np.zeros((t, model.nq))
    qvel = np.zeros((t, model.nv))
    qpos[:, idx.root_qpos] = np.concatenate((root_pos, root_quat), axis=-1)
    qpos[:, idx.joint_qpos] = joint_pos
    qvel[:, idx.root_qvel] = np.concatenate((root_lin_vel, quat_rotate_inverse(root_quat, root_ang_vel)), axis=-1)
    qvel[:, idx.joint_qvel] = joint_vel
    return qpos, qvel


def body_states(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, ids: np.ndarray) -> BodyStates:
    """Forward kinematics and body velocities of bodies ``ids`` for each of T frames.

    One ``mj_kinematics`` + ``mj_comPos`` + ``mj_comVel`` per frame (offline, about
    20 us each); the transfer of the spatial velocities to the body origins is
    vectorized over frames and bodies afterwards.
    """
    data = mujoco.MjData(model)
    t = len(qpos)
    pos = np.empty((t, len(ids), 3))
    quat = np.empty((t, len(ids), 4))
    cvel = np.empty((t, len(ids), 6))
    com = np.empty((t, len(ids), 3))
    root_of = model.body_rootid[ids]
    for k in range(t):
        data.qpos[:] = qpos[k]
        data.qvel[:] = qvel[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        pos[k] = data.xpos[ids]
        quat[k] = data.xquat[ids]
        cvel[k] = data.cvel[ids]
        com[k] = data.subtree_com[root_of]
    # cvel is (omega, v) of each body at its tree's centre of mass, world-aligned (as
    # mj_objectVelocity): move the linear part to the body origin, v_p = v_c + omega x (p - c).
    ang = cvel[..., :3]
    lin = cvel[..., 3:] + np.cross(ang, pos - com)
    return BodyStates(pos_w=pos, quat_w=quat_continuous(quat), lin_vel_w=lin, ang_vel_w=ang)


def _checked(value: np.ndarray, name: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    value = np.asarray(value, dtype=np.float64)
    if value.shape != shape:
        raise MotionFormatError(f"{where}: {name!r} has shape {value.shape}, expected {shape}")
    if not np.all(np.isfinite(value)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
        raise MotionFormatError(f"{where}: {name!r} has a non-finite value at index {bad}")
    return value


def check_unit_quats(q: np.ndarray, name: str, where: str, tol: float = QUAT_NORM_TOL) -> None:
    """Raise naming ``name`` and the first offending frame when quaternions are not unit length."""
    norms = np.linalg.norm(q, axis=-1)
    bad = np.abs(norms - 1.0) > tol
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise MotionFormatError(
            f"{where}: {name!r} holds a quaternion of norm {norms[first]:.6f} at index {first}; "
            f"expected unit quaternions (|norm - 1| <= {tol})"
        )


def clip_from_joint_angles(
    fps: float,
    joint_pos: np.ndarray,
    root_pos: np.ndarray,
    root_quat: np.ndarray,
    *,
    g_inter: np.ndarray | None = None,
    name: str = "",
    text: str = "",
    source: str = "",
    difficulty: int = 0,
    model: mujoco.MjModel | None = None,
) -> MotionClip:
    """A complete clip from joint angles (T, 29) in JOINT_NAMES order and a world root trajectory.

    ``root_pos`` (T, 3) is the pelvis position, ``root_quat`` (T, 4) its orientation
    in wxyz (renormalized; signs made continuous). Velocities are computed as the
    module docstring says; tracked-body states come from ``model`` (default: the
    built-in G1). ``g_inter`` (T, 33), e.g. human-derived targets, is kept as given;
    when None it is the robot's own interaction-body positions and velocities and
    its root angular velocity.
    """
    where = name or "clip_from_joint_angles"
    fps = float(fps)
    if not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise MotionFormatError(f"{where}: 'fps' must be a frame rate of {FPS_RANGE[0]:g}-{FPS_RANGE[1]:g} Hz, "
                                f"got {fps}")
    t = int(np.shape(joint_pos)[0]) if np.ndim(joint_pos) >= 1 else 0
    if t < 2:
        raise MotionFormatError(f"{where}: a clip needs at least 2 frames, 'joint_pos' has shape {np.shape(joint_pos)}")
    joint_pos = _checked(joint_pos, "joint_pos", (t, N_JOINTS), where)
    model = default_model() if model is None else model
    _check_joint_range(joint_pos, model, where)
    root_pos = _checked(root_pos, "root_pos", (t, 3), where)
    root_quat = _checked(root_quat, "root_quat", (t, 4), where)
    check_unit_quats(root_quat, "root_quat", where)
    root_quat = quat_continuous(quat_normalize(root_quat))
    if g_inter is not None:
        g_inter = _checked(g_inter, "g_inter", (t, G_INTER_DIM), where)

    dt = 1.0 / fps
    joint_vel = np.gradient(joint_pos, dt, axis=0)
    root_lin_vel = np.gradient(root_pos, dt, axis=0)
    root_ang_vel = angular_velocity_from_quats(root_quat, dt)

    qpos, qvel = generalized_coordinates(model, joint_pos, root_pos, root_quat, joint_vel, root_lin_vel, root_ang_vel)
    bodies = body_states(model, qpos, qvel, body_ids(model, TRACKED_BODIES))
    if g_inter is None:
        inter = [TRACKED_BODIES.index(body) for body in INTERACTION_BODIES]
        g_inter = pack_g_inter(bodies.pos_w[:, inter], bodies.lin_vel_w[:, inter], root_ang_vel)

    return MotionClip(
        fps=fps, joint_pos=joint_pos, joint_vel=joint_vel,
        root_pos=root_pos, root_quat=root_quat, root_lin_vel=root_lin_vel, root_ang_vel=root_ang_vel,
        body_names=TRACKED_BODIES, body_pos_w=bodies.pos_w, body_quat_w=bodies.quat_w,
        body_lin_vel_w=bodies.lin_vel_w, body_ang_vel_w=bodies.ang_vel_w, g_inter=g_inter,
        difficulty=difficulty, text=text, source=source, name=name,
    )


def _check_joint_range(joint_pos: np.ndarray, model: mujoco.MjModel, where: str) -> None:
    """Refuse joint angles that no G1 can reach (beyond its limits by :data:`JOINT_RANGE_MARGIN`):
    a file in degrees, or in another robot's joint order, is wrong, not a motion."""
    lo, hi = model.jnt_range[_indices(model).joint_ids].T
    excess = np.maximum(lo - joint_pos, joint_pos - hi)
    if np.any(excess > JOINT_RANGE_MARGIN):
        frame, joint = np.unravel_index(int(np.argmax(excess)), excess.shape)
        raise MotionFormatError(
            f"{where}: joint {JOINT_NAMES[joint]!r} is {joint_pos[frame, joint]:.3f} rad at frame {frame}, "
            f"{excess[frame, joint]:.2f} rad beyond its range [{lo[joint]:.2f}, {hi[joint]:.2f}]; joint angles are "
            f"radians in Unitree's joint order")


def clip_body_states(clip: MotionClip, names: tuple[str, ...] | list[str],
                     model: mujoco.MjModel | None = None) -> BodyStates:
    """States of any bodies (not only the tracked ones) along ``clip``, from its own velocities."""
    model = default_model() if model is None else model
    qpos, qvel = generalized_coordinates(model, clip.joint_pos, clip.root_pos, clip.root_quat,
                                         clip.joint_vel, clip.root_lin_vel, clip.root_ang_vel)
    return body_states(model, qpos, qvel, body_ids(model, names))
