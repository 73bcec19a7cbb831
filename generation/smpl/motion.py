"""SMPLMotion: a human motion as SMPL pose parameters, and its forward kinematics.

Coordinate frames are stated in one place here. SMPL's body frame is Y-up with the person
facing +z and their left along +x. ZeroWBC's world (MuJoCo, the G1) is Z-up with the robot
facing +x and its left along +y. :data:`Y_UP_TO_Z_UP` maps the first to the second
(x -> y, y -> z, z -> x). A motion records which world its global orientation and
translation live in (``up_axis``): AMASS files are already Z-up; HumanML3D is Y-up.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from generation.smpl import skeleton
from zerowbc_envs.utils import rotations as rot

# Rotation taking Y-up SMPL coordinates (facing +z) into the Z-up world (facing +x).
Y_UP_TO_Z_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


class SMPLFormatError(ValueError):
    """An SMPL motion array or file does not have the documented layout."""


@dataclass
class SMPLMotion:
    """fps, pose (T, 66) axis-angle (global orientation first, then joints 1-21), translation (T, 3)."""

    fps: float
    pose: np.ndarray
    trans: np.ndarray
    betas: np.ndarray | None = None
    text: str = ""
    up_axis: str = "z"
    name: str = ""
    source: str = ""
    gender: str = "neutral"
    texts: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.pose = np.asarray(self.pose, dtype=np.float64)
        self.trans = np.asarray(self.trans, dtype=np.float64)
        where = self.name or "SMPLMotion"
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise SMPLFormatError(f"{where}: fps must be positive, got {self.fps}")
        if self.pose.ndim != 2 or self.pose.shape[1] != skeleton.POSE_DIM:
            raise SMPLFormatError(f"{where}: pose has shape {self.pose.shape}, expected (T, {skeleton.POSE_DIM})")
        if self.trans.shape != (len(self.pose), 3):
            raise SMPLFormatError(f"{where}: trans has shape {self.trans.shape}, expected ({len(self.pose)}, 3)")
        for key in ("pose", "trans"):
            if not np.all(np.isfinite(getattr(self, key))):
                raise SMPLFormatError(f"{where}: {key} has non-finite values")
        if self.up_axis not in ("y", "z"):
            raise SMPLFormatError(f"{where}: up_axis must be 'y' or 'z', got {self.up_axis!r}")
        if self.betas is not None:
            self.betas = np.asarray(self.betas, dtype=np.float64).reshape(-1)

    @property
    def num_frames(self) -> int:
        return len(self.pose)

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps

    @property
    def global_orient(self) -> np.ndarray:
        return self.pose[:, :3]

    def local_rotations(self) -> np.ndarray:
        """(T, 22, 3, 3) rotation matrices of the pose (index 0: global orientation)."""
        aa = self.pose.reshape(-1, skeleton.NUM_POSED_JOINTS, 3)
        return rot.quat_to_matrix(rot.axis_angle_to_quat(aa))

    def to_z_up(self) -> SMPLMotion:
        """The same motion in the Z-up world (no-op when already Z-up)."""
        if self.up_axis == "z":
            return self
        return rotate_world(self, Y_UP_TO_Z_UP, up_axis="z")


def rotate_world(motion: SMPLMotion, rotation: np.ndarray, up_axis: str | None = None) -> SMPLMotion:
    """Apply a world rotation R: global orientation R * G, translation so that the pelvis moves to R * p.

    SMPL rotates about the rest pelvis J0, so the pelvis sits at trans + J0; keeping that under R
    gives trans' = R (trans + J0) - J0.
    """
    j0 = skeleton.REST_OFFSETS[0]
    glob = motion.local_rotations()[:, 0]
    new_glob = rotation @ glob
    pose = motion.pose.copy()
    pose[:, :3] = rot.quat_to_axis_angle(rot.matrix_to_quat(new_glob))
    trans = (motion.trans + j0) @ rotation.T - j0
    return replace(motion, pose=pose, trans=trans, up_axis=up_axis or motion.up_axis)


def forward_kinematics(motion: SMPLMotion, offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World joint positions (T, 22, 3) and orientations (T, 22, 3, 3) with the neutral skeleton.

    ``offsets`` (22, 3) replaces the neutral rest offsets (e.g. a scaled or user skeleton).
    """
    offsets = skeleton.REST_OFFSETS if offsets is None else np.asarray(offsets)
    local = motion.local_rotations()
    t = motion.num_frames
    n = skeleton.NUM_POSED_JOINTS
    positions = np.empty((t, n, 3))
    orientations = np.empty((t, n, 3, 3))
    orientations[:, 0] = local[:, 0]
    positions[:, 0] = motion.trans + offsets[0]
    for joint in range(1, n):
        parent = skeleton.PARENTS[joint]
        orientations[:, joint] = orientations[:, parent] @ local[:, joint]
        positions[:, joint] = positions[:, parent] + np.einsum("tij,j->ti", orientations[:, parent], offsets[joint])
    return positions, orientations


def exact_forward_kinematics(motion: SMPLMotion, model_path: str) -> np.ndarray:
    """Joint positions (T, 22, 3) from the licensed SMPL model files with the motion's betas (needs smplx)."""
    try:
        import smplx
        import torch
    except ImportError as error:
        raise ImportError("exact SMPL kinematics needs the optional packages 'smplx' and 'torch' and the user's "
                          "licensed SMPL model files; the neutral skeleton is used otherwise") from error
    body = smplx.create(model_path, model_type="smpl", gender=motion.gender, batch_size=motion.num_frames)
    betas = np.zeros((motion.num_frames, 10)) if motion.betas is None else np.tile(motion.betas[:10],
                                                                                   (motion.num_frames, 1))
    body_pose = np.concatenate((motion.pose[:, 3:], np.zeros((motion.num_frames, 6))), axis=1)  # + hands
    with torch.no_grad():
        output = body(global_orient=torch.as_tensor(motion.pose[:, :3], dtype=torch.float32),
                      body_pose=torch.as_tensor(body_pose, dtype=torch.float32),
                      transl=torch.as_tensor(motion.trans, dtype=torch.float32),
                      betas=torch.as_tensor(betas, dtype=torch.float32))
    return output.joints[:, :skeleton.NUM_POSED_JOINTS].numpy().astype(np.float64)


@dataclass
class JointMotion:
    """A human motion as 22 SMPL joint positions per frame, in ZeroWBC's Z-up world (metres).

    The input of retargeting for sources that give positions, not rotations (HumanML3D), and
    what :meth:`from_smpl` makes of an :class:`SMPLMotion` with the neutral skeleton.

    - ``fps``: frames per second.
    - ``joints``: (T, 22, 3) positions, joint order :data:`skeleton.JOINT_NAMES` (pelvis first),
      Z-up world (MuJoCo's, the G1's): up is +z; a motion has no fixed heading, but HumanML3D
      clips start facing +x with the person's left along +y.
    - ``text``: the main description ("" when none); ``texts``: every description of the whole clip.
    - ``name``, ``source``: identifier and provenance (dataset and file).
    """

    fps: float
    joints: np.ndarray
    text: str = ""
    texts: list[str] = field(default_factory=list)
    name: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        self.joints = np.asarray(self.joints, dtype=np.float64)
        where = self.name or "JointMotion"
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise SMPLFormatError(f"{where}: fps must be positive, got {self.fps}")
        expected = (skeleton.NUM_POSED_JOINTS, 3)
        if self.joints.ndim != 3 or self.joints.shape[1:] != expected:
            raise SMPLFormatError(f"{where}: joints has shape {self.joints.shape}, expected (T, 22, 3)")
        if not np.all(np.isfinite(self.joints)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(self.joints))[0])
            raise SMPLFormatError(f"{where}: joints has a non-finite value at index {bad}")
        if not self.text and self.texts:
            self.text = self.texts[0]

    @property
    def num_frames(self) -> int:
        return len(self.joints)

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps

    @classmethod
    def from_smpl(cls, motion: SMPLMotion, offsets: np.ndarray | None = None) -> JointMotion:
        """The joint positions of ``motion`` (neutral skeleton unless ``offsets``), in the Z-up world."""
        positions, _ = forward_kinematics(motion.to_z_up(), offsets)
        return cls(fps=motion.fps, joints=positions, text=motion.text, texts=list(motion.texts),
                   name=motion.name, source=motion.source)
