"""The body the procedural motions move: SMPL joint indices, limb lengths, reach and timing constants,
per-motion :class:`BodyStyle`, and standing foot placement."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generation.data import quality
from generation.data.paths import planar, rot_x, rot_z
from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP

# --------------------------------------------------------------------------------------------
# Skeleton constants (index pairs are (left, right)).
_REST = skeleton.REST_OFFSETS
_REST_POS = skeleton.rest_joint_positions() - skeleton.rest_joint_positions()[0]
HIP = (skeleton.index("left_hip"), skeleton.index("right_hip"))
KNEE = (skeleton.index("left_knee"), skeleton.index("right_knee"))
ANKLE = (skeleton.index("left_ankle"), skeleton.index("right_ankle"))
TOE = (skeleton.index("left_foot"), skeleton.index("right_foot"))
COLLAR = (skeleton.index("left_collar"), skeleton.index("right_collar"))
SHOULDER = (skeleton.index("left_shoulder"), skeleton.index("right_shoulder"))
ELBOW = (skeleton.index("left_elbow"), skeleton.index("right_elbow"))
WRIST = (skeleton.index("left_wrist"), skeleton.index("right_wrist"))
SPINE = (skeleton.index("spine1"), skeleton.index("spine2"), skeleton.index("spine3"))
SPINE_SHARE = (0.4, 0.3, 0.3)
NECK = skeleton.index("neck")
SIDE = (1.0, -1.0)  # left is +y of the heading frame
KNEE_HINGE = np.array([1.0, 0.0, 0.0])  # knee flexion: +x
ELBOW_HINGE = (np.array([0.0, -1.0, 0.0]), np.array([0.0, 1.0, 0.0]))  # elbow flexion: -y left, +y right

ANKLE_SOLE = quality.SOLE_OFFSETS[:, 0]  # ankle joint height above the sole, per side
ANKLE_BACK = float(-_REST_POS[list(ANKLE), 2].mean())  # ankles stand this far behind the pelvis
HIP_DROP = float(-_REST_POS[list(HIP), 1].mean())

FPS = 30.0
MIN_DURATION, MAX_DURATION = 5.0, 15.0
STEP_MAX = 0.68  # m, longest step the gait takes
LEG_REACH = 0.99  # fraction of the straight leg the pelvis may use
ARM_REACH = 0.95  # fraction of the straight arm used to reach a grasp


def _chain_max(upper: np.ndarray, lower: np.ndarray, hinge: np.ndarray) -> float:
    """Longest distance a two-link chain spans when its hinge is straightened."""
    w_par = (lower @ hinge) * hinge
    w_perp = lower - w_par
    m = np.hypot(upper @ w_perp, upper @ np.cross(hinge, w_perp))
    return float(np.sqrt(upper @ upper + lower @ lower + 2 * upper @ w_par + 2 * m))


LEG_LENGTH = np.array([_chain_max(_REST[KNEE[s]], _REST[ANKLE[s]], KNEE_HINGE) for s in range(2)])
ARM_LENGTH = np.array([_chain_max(_REST[ELBOW[s]], _REST[WRIST[s]], ELBOW_HINGE[s]) for s in range(2)])


@dataclass
class BodyStyle:
    """Per-motion style parameters, drawn once per motion."""

    step_length: float  # m, nominal step (one footfall to the next, opposite foot)
    cadence: float  # steps per second
    swing_fraction: float  # share of a step the swing foot is in the air
    half_width: float  # m, lateral offset of each ankle from the path
    clearance: float  # m, swing foot sole height at mid swing
    stand_height: float  # m, pelvis height when standing
    arm_swing: float  # m, forward/back wrist excursion at full swing
    sway: float  # m, lateral pelvis sway when walking
    pelvis_rotation: float  # rad, pelvic rotation amplitude when walking
    lean: float  # rad, forward trunk lean when walking

    @property
    def step_time(self) -> float:
        return 1.0 / self.cadence

    @classmethod
    def sample(cls, rng: np.random.Generator) -> BodyStyle:
        vertical = LEG_LENGTH.mean() * rng.uniform(0.982, 0.988)
        stand = float(ANKLE_SOLE.mean() + HIP_DROP + np.sqrt(vertical**2 - 0.05**2))
        return cls(step_length=float(rng.uniform(0.55, 0.65)), cadence=float(rng.uniform(1.8, 2.0)),
                   swing_fraction=float(rng.uniform(0.72, 0.78)), half_width=float(rng.uniform(0.085, 0.11)),
                   clearance=float(rng.uniform(0.07, 0.10)), stand_height=stand,
                   arm_swing=float(rng.uniform(0.10, 0.17)), sway=float(rng.uniform(0.015, 0.03)),
                   pelvis_rotation=float(np.deg2rad(rng.uniform(3, 6))), lean=float(np.deg2rad(rng.uniform(2, 5))))


def stance(center: np.ndarray, heading: float, half_width: float) -> np.ndarray:
    """(2, 3) ankle positions of a person standing at ``center`` (pelvis xy) facing ``heading``."""
    out = np.zeros((2, 3))
    for side in range(2):
        rel = np.array([-ANKLE_BACK, SIDE[side] * half_width, 0.0])
        out[side] = np.append(np.asarray(center, dtype=float)[:2], ANKLE_SOLE[side]) + planar(heading, rel)
    return out


def _toe_offset(side: int, yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """World vector ankle -> foot joint for a foot at ``yaw`` pitched toe-down by ``pitch``."""
    return (rot_z(yaw) @ Y_UP_TO_Z_UP @ rot_x(pitch)) @ _REST[TOE[side]]
