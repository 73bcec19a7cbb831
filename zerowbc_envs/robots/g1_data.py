"""Published kinematic and inertial numbers of the Unitree G1 29-DoF (rev 1.0).

The numbers are the robot's public description (Unitree's G1 URDF/MJCF, as also
carried by MuJoCo Menagerie's ``unitree_g1``): body offsets and orientations in
the parent frame, joint axes and ranges, link masses, centres of mass and
principal inertias, actuator effort limits, and rotor armatures of the motor
types (BeyondMimic's table). Only numbers are taken; the model is assembled by
:mod:`zerowbc_envs.robots.g1`.

The right side is the mirror image of the left side through the sagittal (x-z)
plane: positions flip y, rotations (w, x, y, z) become (w, -x, y, -z), and the
ranges of roll and yaw joints (axes x and z) flip sign and order.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

# Rotor armature [kg m^2] of the G1's motor types (reflected through the gearbox).
ARMATURE_5020 = 0.003609725
ARMATURE_7520_14 = 0.010177520
ARMATURE_7520_22 = 0.025101925
ARMATURE_4010 = 0.00425
# Ankles and waist roll/pitch are driven by two 5020 motors through linkages.
ARMATURE_2X5020 = 2.0 * ARMATURE_5020

# Unitree's published robot mass (G1 basic, about 35 kg with battery); the
# link masses below sum to 33.34 kg.
PUBLISHED_MASS_KG = 35.0
# Standing height of the pelvis origin with all joints at zero, feet on the floor.
PUBLISHED_PELVIS_HEIGHT_M = 0.793


@dataclass(frozen=True)
class JointData:
    name: str
    axis: tuple[float, float, float]
    range: tuple[float, float]
    effort: float
    armature: float


@dataclass(frozen=True)
class LinkData:
    """One rigid link: pose in the parent frame, inertia, and the joint that moves it."""

    name: str
    parent: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    mass: float
    com: tuple[float, float, float]
    inertia_quat: tuple[float, float, float, float]
    inertia: tuple[float, float, float]
    joint: JointData | None


_ID = (1.0, 0.0, 0.0, 0.0)

PELVIS = LinkData(
    "pelvis", "world", (0.0, 0.0, PUBLISHED_PELVIS_HEIGHT_M), _ID,
    3.813, (0.0, 0.0, -0.07605), (1.0, 0.0, -0.000399148, 0.0), (0.010549, 0.0093089, 0.0079184), None,
)

LEFT_LEG = (
    LinkData("left_hip_pitch_link", "pelvis", (0.0, 0.064452, -0.1027), _ID,
             1.35, (0.002741, 0.047791, -0.02606), (0.954862, 0.293964, 0.0302556, 0.030122),
             (0.00181517, 0.00153422, 0.00116212),
             JointData("left_hip_pitch_joint", (0, 1, 0), (-2.5307, 2.8798), 88.0, ARMATURE_7520_14)),
    LinkData("left_hip_roll_link", "left_hip_pitch_link", (0.0, 0.052, -0.030465), (0.996179, 0.0, -0.0873386, 0.0),
             1.52, (0.029812, -0.001045, -0.087934), (0.977808, -1.97119e-05, 0.205576, -0.0403793),
             (0.00254986, 0.00241169, 0.00148755),
             JointData("left_hip_roll_joint", (1, 0, 0), (-0.5236, 2.9671), 139.0, ARMATURE_7520_22)),
    LinkData("left_hip_yaw_link", "left_hip_roll_link", (0.025001, 0.0, -0.12412), _ID,
             1.702, (-0.057709, -0.010981, -0.15078), (0.600598, 0.15832, 0.223482, 0.751181),
             (0.00776166, 0.00717575, 0.00160139),
             JointData("left_hip_yaw_joint", (0, 0, 1), (-2.7576, 2.7576), 88.0, ARMATURE_7520_14)),
    LinkData("left_knee_link", "left_hip_yaw_link", (-0.078273, 0.0021489, -0.17734), (0.996179, 0.0, 0.0873386, 0.0),
             1.932, (0.005457, 0.003964, -0.12074), (0.923418, -0.0327699, 0.0158246, 0.382067),
             (0.0113804, 0.0112778, 0.00146458),
             JointData("left_knee_joint", (0, 1, 0), (-0.087267, 2.8798), 139.0, ARMATURE_7520_22)),
    LinkData("left_ankle_pitch_link", "left_knee_link", (0.0, -9.4445e-05, -0.30001), _ID,
             0.074, (-0.007269, 0.0, 0.011137), (0.603053, 0.369225, 0.369225, 0.603053),
             (1.89e-05, 1.40805e-05, 6.9195e-06),
             JointData("left_ankle_pitch_joint", (0, 1, 0), (-0.87267, 0.5236), 50.0, ARMATURE_2X5020)),
    LinkData("left_ankle_roll_link", "left_ankle_pitch_link", (0.0, 0.0, -0.017558), _ID,
             0.608, (0.026505, 0.0, -0.016425), (-0.000481092, 0.728482, -0.000618967, 0.685065),
             (0.00167218, 0.0016161, 0.000217621),
             JointData("left_ankle_roll_joint", (1, 0, 0), (-0.2618, 0.2618), 50.0, ARMATURE_2X5020)),
)

WAIST = (
    LinkData("waist_yaw_link", "pelvis", (0.0, 0.0, 0.0), _ID,
             0.214, (0.003494, 0.000233, 0.018034), (0.289697, 0.591001, -0.337795, 0.672821),
             (0.000163531, 0.000107714, 0.000102205),
             JointData("waist_yaw_joint", (0, 0, 1), (-2.618, 2.618), 88.0, ARMATURE_7520_14)),
    LinkData("waist_roll_link", "waist_yaw_link", (-0.0039635, 0.0, 0.044), _ID,
             0.086, (0.0, 2.3e-05, 0.0), (0.5, 0.5, -0.5, 0.5), (8.245e-06, 7.079e-06, 6.339e-06),
             JointData("waist_roll_joint", (1, 0, 0), (-0.52, 0.52), 50.0, ARMATURE_2X5020)),
    LinkData("torso_link", "waist_roll_link", (0.0, 0.0, 0.0), _ID,
             7.818, (0.00203158, 0.000339683, 0.184568), (0.999803, -6.03319e-05, 0.0198256, 0.00131986),
             (0.121847, 0.109825, 0.0273735),
             JointData("waist_pitch_joint", (0, 1, 0), (-0.52, 0.52), 50.0, ARMATURE_2X5020)),
)

LEFT_ARM = (
    LinkData("left_shoulder_pitch_link", "torso_link", (0.0039563, 0.10022, 0.24778),
             (0.990264, 0.139201, 1.38722e-05, -9.86868e-05),
             0.718, (0.0, 0.035892, -0.011628), (0.654152, 0.0130458, -0.326267, 0.68225),
             (0.000465864, 0.000432842, 0.000406394),
             JointData("left_shoulder_pitch_joint", (0, 1, 0), (-3.0892, 2.6704), 25.0, ARMATURE_5020)),
    LinkData("left_shoulder_roll_link", "left_shoulder_pitch_link", (0.0, 0.038, -0.013831),
             (0.990268, -0.139172, 0.0, 0.0),
             0.643, (-0.000227, 0.00727, -0.063243), (0.701256, -0.0196223, -0.00710317, 0.712604),
             (0.000691311, 0.000618011, 0.000388977),
             JointData("left_shoulder_roll_joint", (1, 0, 0), (-1.5882, 2.2515), 25.0, ARMATURE_5020)),
    LinkData("left_shoulder_yaw_link", "left_shoulder_roll_link", (0.0, 0.00624, -0.1032), _ID,
             0.734, (0.010773, -0.002949, -0.072009), (0.716879, -0.0964829, -0.0679942, 0.687134),
             (0.00106187, 0.00103217, 0.000400661),
             JointData("left_shoulder_yaw_joint", (0, 0, 1), (-2.618, 2.618), 25.0, ARMATURE_5020)),
    LinkData("left_elbow_link", "left_shoulder_yaw_link", (0.015783, 0.0, -0.080518), _ID,
             0.6, (0.064956, 0.004454, -0.010062), (0.541765, 0.636132, 0.388821, 0.388129),
             (0.000443035, 0.000421612, 0.000259353),
             JointData("left_elbow_joint", (0, 1, 0), (-1.0472, 2.0944), 25.0, ARMATURE_5020)),
    LinkData("left_wrist_roll_link", "left_elbow_link", (0.1, 0.00188791, -0.01), _ID,
             0.085445, (0.0171394, 0.000537591, 4.8864e-07), (0.575338, 0.411667, -0.574906, 0.411094),
             (5.48211e-05, 4.96646e-05, 3.57798e-05),
             JointData("left_wrist_roll_joint", (1, 0, 0), (-1.97222, 1.97222), 25.0, ARMATURE_5020)),
    LinkData("left_wrist_pitch_link", "left_wrist_roll_link", (0.038, 0.0, 0.0), _ID,
             0.48405, (0.0229999, -0.00111685, -0.00111658), (0.249998, 0.661363, 0.293036, 0.643608),
             (0.000430353, 0.000429873, 0.000164648),
             JointData("left_wrist_pitch_joint", (0, 1, 0), (-1.61443, 1.61443), 5.0, ARMATURE_4010)),
    LinkData("left_wrist_yaw_link", "left_wrist_pitch_link", (0.046, 0.0, 0.0), _ID,
             0.254576, (0.0708244, 0.000191745, 0.00161742), (0.510571, 0.526295, 0.468078, 0.493188),
             (0.000646113, 0.000559993, 0.000147566),
             JointData("left_wrist_yaw_joint", (0, 0, 1), (-1.61443, 1.61443), 5.0, ARMATURE_4010)),
)


def _mirror_quat(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    w, x, y, z = q
    return (w, -x, y, -z)


def _mirror(link: LinkData) -> LinkData:
    """The right-side twin of a left-side link (reflection through the x-z plane)."""

    def flip(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (p[0], -p[1], p[2])

    def right(name: str) -> str:
        return name.replace("left_", "right_", 1)

    joint = link.joint
    if joint is not None:
        lo, hi = joint.range
        flips = joint.axis[1] == 0  # roll (x) and yaw (z) joints change sign under the mirror
        joint = replace(joint, name=right(joint.name), range=(-hi, -lo) if flips else (lo, hi))
    return replace(
        link,
        name=right(link.name),
        parent=right(link.parent),
        pos=flip(link.pos),
        quat=_mirror_quat(link.quat),
        com=flip(link.com),
        inertia_quat=_mirror_quat(link.inertia_quat),
        joint=joint,
    )


RIGHT_LEG = tuple(_mirror(link) for link in LEFT_LEG)
RIGHT_ARM = tuple(_mirror(link) for link in LEFT_ARM)

# Depth-first order, as MuJoCo numbers bodies: pelvis, left leg, right leg, waist and torso, arms.
LINKS: tuple[LinkData, ...] = (PELVIS, *LEFT_LEG, *RIGHT_LEG, *WAIST, *LEFT_ARM, *RIGHT_ARM)

# Unitree's joint order (the order of the 29-d action and of the field's motion files).
JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
    "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint",
    "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint",
    "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)

# Names used by older G1 descriptions, mapped to the current ones (for reading old files).
LEGACY_JOINT_NAMES: dict[str, str] = {
    "torso_joint": "waist_yaw_joint",
    "left_elbow_pitch_joint": "left_elbow_joint",
    "right_elbow_pitch_joint": "right_elbow_joint",
    "left_elbow_roll_joint": "left_wrist_roll_joint",
    "right_elbow_roll_joint": "right_wrist_roll_joint",
}

JOINTS: dict[str, JointData] = {link.joint.name: link.joint for link in LINKS if link.joint is not None}
assert tuple(sorted(JOINTS)) == tuple(sorted(JOINT_NAMES)), "joint table and joint order disagree"

# The default (nominal) standing pose: slightly bent knees, arms relaxed (BeyondMimic's G1 pose).
DEFAULT_JOINT_POS: dict[str, float] = {
    "left_hip_pitch_joint": -0.312, "right_hip_pitch_joint": -0.312,
    "left_knee_joint": 0.669, "right_knee_joint": 0.669,
    "left_ankle_pitch_joint": -0.363, "right_ankle_pitch_joint": -0.363,
    "left_shoulder_pitch_joint": 0.2, "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2, "right_shoulder_roll_joint": -0.2,
    "left_elbow_joint": 0.6, "right_elbow_joint": 0.6,
}
DEFAULT_ROOT_HEIGHT = 0.76


def default_joint_pos() -> np.ndarray:
    """The default pose as a (29,) array in :data:`JOINT_NAMES` order."""
    return np.array([DEFAULT_JOINT_POS.get(name, 0.0) for name in JOINT_NAMES])
