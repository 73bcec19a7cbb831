"""The human side of retargeting: joint positions and orientations in the Z-up world, resampled to
the output rate, checked, and scaled segment by segment to the G1's proportions (steps 1-3 of
:mod:`generation.retarget.ik`). The scaled targets are also the clip's ``g_inter``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from generation.retarget import mapping
from generation.retarget.mapping import BY_KEY, CORRESPONDENCE, FOOT_KEYS, INTERACTION_KEYS, KEYS, RetargetConfig
from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP, forward_kinematics
from zerowbc_envs.motion.clip import pack_g_inter
from zerowbc_envs.motion.resample import interpolation_weights, lerp_frames, resample_times, slerp_frames
from zerowbc_envs.utils import rotations as rot

KEY_INDEX = {key: i for i, key in enumerate(KEYS)}
FOOT_INDEX = tuple(KEY_INDEX[key] for key in FOOT_KEYS)
# Joints whose orientation a joint-position motion gets from its positions (the rest are position-only).
_ESTIMATED_FRAMES = ("pelvis", "spine3", "left_ankle", "right_ankle")


class RetargetError(ValueError):
    """A motion cannot be retargeted (too short, degenerate skeleton, IK failure)."""


# ---------------------------------------------------------------------------- human kinematics
@dataclass(frozen=True)
class HumanKinematics:
    """A human motion in the Z-up world: joint positions and (where known) joint orientations."""

    fps: float
    positions: np.ndarray  # (T, 22, 3)
    quats: dict[int, np.ndarray]  # SMPL joint index -> (T, 4) wxyz world orientation (rest T-pose = Y_UP_TO_Z_UP)
    from_rotations: bool  # True for SMPL input (every joint orientation is known)

    @property
    def num_frames(self) -> int:
        return len(self.positions)


def _frame(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(T, 3, 3) right-handed frames with y along ``lateral`` and z along ``up`` made orthogonal to it."""
    y = lateral / np.maximum(np.linalg.norm(lateral, axis=-1, keepdims=True), 1e-9)
    z = up - np.sum(up * y, axis=-1, keepdims=True) * y
    z = z / np.maximum(np.linalg.norm(z, axis=-1, keepdims=True), 1e-9)
    return np.stack((np.cross(y, z), y, z), axis=-1)


def _forward_frame(forward: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """(T, 3, 3) frames with x along ``forward`` and y along ``lateral`` made orthogonal to it."""
    x = forward / np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-9)
    y = lateral - np.sum(lateral * x, axis=-1, keepdims=True) * x
    y = y / np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
    return np.stack((x, y, np.cross(x, y)), axis=-1)


def _position_frames(joints: np.ndarray) -> dict[str, np.ndarray]:
    """Frames built from positions (T, 22, 3) for :data:`_ESTIMATED_FRAMES`."""
    j = {name: joints[..., skeleton.index(name), :] for name in skeleton.JOINT_NAMES}
    pelvis = _frame(j["left_hip"] - j["right_hip"], j["spine1"] - j["pelvis"])
    chest = _frame(j["left_shoulder"] - j["right_shoulder"], j["neck"] - j["spine3"])
    lateral = pelvis[..., :, 1]
    return {
        "pelvis": pelvis, "spine3": chest,
        "left_ankle": _forward_frame(j["left_foot"] - j["left_ankle"], lateral),
        "right_ankle": _forward_frame(j["right_foot"] - j["right_ankle"], lateral),
    }


def estimate_orientations(joints: np.ndarray) -> dict[int, np.ndarray]:
    """World orientations (T, 4) of the pelvis, spine3 and ankles from joint positions alone.

    Each is ``F(t) F_rest^T R_rest``: the frame built from the positions, relative to the same frame
    in the neutral T-pose, applied to SMPL's rest orientation; so the T-pose gives exactly the rest
    orientations and the G1 offsets of :func:`mapping.calibrate` apply unchanged.
    """
    frames = _position_frames(np.asarray(joints, dtype=np.float64))
    rest = _position_frames(mapping.smpl_rest_positions())
    out = {}
    for name, frame in frames.items():
        matrix = frame @ (rest[name].T @ Y_UP_TO_Z_UP)
        out[skeleton.index(name)] = rot.quat_continuous(rot.matrix_to_quat(matrix))
    return out


def human_kinematics(motion: Any) -> HumanKinematics:
    """The Z-up joint positions and orientations of an SMPL motion (has ``pose`` and ``trans``) or of a
    joint-position motion (has ``joints`` (T, 22, 3), Z-up, SMPL joint order)."""
    if hasattr(motion, "pose") and hasattr(motion, "trans"):
        positions, matrices = forward_kinematics(motion.to_z_up())
        needed = sorted({c.joint_index for c in CORRESPONDENCE})
        quats = {j: rot.quat_continuous(rot.matrix_to_quat(matrices[:, j])) for j in needed}
        return HumanKinematics(float(motion.fps), positions, quats, True)
    if hasattr(motion, "joints"):
        joints = np.asarray(motion.joints, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (skeleton.NUM_POSED_JOINTS, 3):
            raise RetargetError(f"{motion_name(motion)}: joints has shape {joints.shape}, expected (T, 22, 3)")
        if not np.all(np.isfinite(joints)):
            raise RetargetError(f"{motion_name(motion)}: joints has non-finite values")
        return HumanKinematics(float(motion.fps), joints, estimate_orientations(joints), False)
    raise TypeError(f"cannot retarget a {type(motion).__name__}: expected an SMPLMotion (pose, trans) or a motion "
                    "with joint positions (fps, joints (T, 22, 3), name, text)")


def resample_human(human: HumanKinematics, fps: float) -> HumanKinematics:
    """``human`` at ``fps`` on :func:`resample_times`'s grid (the same object when the rate matches)."""
    if abs(human.fps - fps) <= 1e-9:
        return human
    times = resample_times(human.num_frames, human.fps, fps)
    i0, i1, w = interpolation_weights(times, human.fps, human.num_frames)
    quats = {j: slerp_frames(q, i0, i1, w) for j, q in human.quats.items()}
    return HumanKinematics(fps, lerp_frames(human.positions, i0, i1, w), quats, human.from_rotations)


def motion_name(motion: Any) -> str:
    return str(getattr(motion, "name", "") or type(motion).__name__)


# Bone lengths a human skeleton must have (m): anything shorter means collapsed or garbage joints.
_MIN_BONE = {"hips": 0.03, "thigh": 0.15, "spine": 0.15}


def check_skeleton(human: HumanKinematics, name: str) -> None:
    """Raise :class:`RetargetError` for joint positions that are not a plausible human skeleton."""
    j = human.positions
    lengths = {
        "hips": np.linalg.norm(j[:, skeleton.index("left_hip")] - j[:, skeleton.index("right_hip")], axis=-1),
        "thigh": np.linalg.norm(j[:, skeleton.index("left_knee")] - j[:, skeleton.index("left_hip")], axis=-1),
        "spine": np.linalg.norm(j[:, skeleton.index("neck")] - j[:, 0], axis=-1),
    }
    for bone, value in lengths.items():
        if not float(np.min(value)) >= _MIN_BONE[bone]:
            raise RetargetError(f"{name}: the {bone} measure {float(np.min(value)):.3f} m in some frame, below "
                                f"{_MIN_BONE[bone]} m: not a human skeleton in metres (SMPL joint order, Z-up)?")


# ---------------------------------------------------------------------------- scaling
@dataclass(frozen=True)
class ScaledHuman:
    """The scaled human targets, per correspondence key (K = len(KEYS)), at the output rate."""

    fps: float
    positions: np.ndarray  # (T, K, 3) targets of the position bodies (torso: the scaled spine3, unused)
    quats: np.ndarray  # (T, K, 4) targets of the orientation bodies (identity where unknown)
    has_orientation: np.ndarray  # (K,) bool
    root_quat: np.ndarray  # (T, 4) the human pelvis orientation (g_inter's root angular velocity)
    height: float  # human height estimate (m)
    scales: dict[str, float]  # the factors used, with "root_horizontal" and "root_vertical"

    @property
    def num_frames(self) -> int:
        return len(self.positions)

    def key(self, name: str) -> np.ndarray:
        return self.positions[:, KEY_INDEX[name]]


def scale_human(human: HumanKinematics, config: RetargetConfig, calibration: mapping.Calibration) -> ScaledHuman:
    """Scale ``human`` onto the G1's proportions (see :mod:`generation.retarget.mapping`)."""
    joints = human.positions
    t = len(joints)
    height = mapping.human_height(joints)
    ratio = mapping.neutral_height() / height
    factors = {**calibration.scale_factors, **config.scale_factors}
    horizontal = (config.root_horizontal_scale or calibration.horizontal_scale) * ratio
    vertical = (config.root_vertical_scale or calibration.vertical_scale) * ratio
    ankles = joints[:, [skeleton.index("left_ankle"), skeleton.index("right_ankle")], 2]
    ankle_plane = float(np.percentile(ankles.min(axis=1), 5.0))  # the flat-stance ankle height
    matrices = {j: rot.quat_to_matrix(q) for j, q in human.quats.items()}

    positions = np.empty((t, len(KEYS), 3))
    pelvis = joints[:, 0]
    origin = pelvis[0, :2]
    positions[:, 0, :2] = origin + horizontal * (pelvis[:, :2] - origin)
    positions[:, 0, 2] = calibration.ankle_height + vertical * (pelvis[:, 2] - ankle_plane)
    for i, c in enumerate(CORRESPONDENCE):
        if c.scale_parent is None:
            continue
        parent = BY_KEY[c.scale_parent]
        offset = joints[:, c.joint_index] - joints[:, parent.joint_index]
        positions[:, i] = positions[:, KEY_INDEX[parent.key]] + factors[c.key] * ratio * offset
        frame_joint = mapping.OFFSET_FRAMES.get(c.key)
        if frame_joint is not None and skeleton.index(frame_joint) in matrices:
            positions[:, i] += matrices[skeleton.index(frame_joint)] @ calibration.position_offsets[c.key]

    # Feet heights are scaled about the floor like the pelvis, not down the leg chain: the G1's thigh
    # and shin proportions differ from the human's, which would lift a scaled foot in a deep squat.
    for i in FOOT_INDEX:
        ankle = joints[:, CORRESPONDENCE[i].joint_index, 2]
        positions[:, i, 2] = calibration.ankle_height + vertical * (ankle - ankle_plane)

    quats = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (t, len(KEYS), 1))
    has_orientation = np.zeros(len(KEYS), dtype=bool)
    for i, c in enumerate(CORRESPONDENCE):
        if c.joint_index in matrices:
            target = matrices[c.joint_index] @ calibration.orientation_offsets[c.key]
            quats[:, i] = rot.quat_continuous(rot.matrix_to_quat(target))
            has_orientation[i] = True
    scales = {key: factors[key] * ratio for key in KEYS}
    scales.update(root_horizontal=horizontal, root_vertical=vertical)
    return ScaledHuman(human.fps, positions, quats, has_orientation, human.quats[0].copy(), height, scales)


def human_g_inter(scaled: ScaledHuman) -> np.ndarray:
    """(T, 33) g_inter of the scaled human: positions and velocities of root, wrists and feet, root angular velocity."""
    pos = scaled.positions[:, [KEY_INDEX[key] for key in INTERACTION_KEYS]]
    dt = 1.0 / scaled.fps
    return pack_g_inter(pos, np.gradient(pos, dt, axis=0), rot.angular_velocity_from_quats(scaled.root_quat, dt))
