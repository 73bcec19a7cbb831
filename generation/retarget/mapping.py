"""The SMPL-joint <-> G1-body correspondence, its scale factors, task weights and frame offsets.

Correspondence (:data:`CORRESPONDENCE`, one row per key)
=====================  ================  =========================  ===========================  ============
key                    SMPL joint        G1 position body           G1 orientation body          scale parent
=====================  ================  =========================  ===========================  ============
pelvis                 pelvis            pelvis                     pelvis                       (root)
torso                  spine3            -- (orientation only)      torso_link                   pelvis
left/right_hip         *_hip             *_hip_roll_link            *_hip_yaw_link               pelvis
left/right_knee        *_knee            *_knee_link                *_knee_link                  *_hip
left/right_foot        *_ankle           *_ankle_roll_link          *_ankle_roll_link            *_knee
left/right_shoulder    *_shoulder        *_shoulder_roll_link       *_shoulder_yaw_link          pelvis
left/right_elbow       *_elbow           *_elbow_link               *_elbow_link                 *_shoulder
left/right_wrist       *_wrist           *_wrist_yaw_link           *_wrist_yaw_link             *_elbow
=====================  ================  =========================  ===========================  ============

Why these bodies:

- An SMPL joint's orientation is the frame of the bone below it, *including* its twist. On the G1
  the thigh twist (hip yaw) and the upper-arm twist (shoulder yaw) come after the hip-roll and
  shoulder-roll links, so those orientations go to ``*_hip_yaw_link`` / ``*_shoulder_yaw_link``,
  while the positions go to the joint centres (the roll-link origins, which are tracked bodies).
- ``torso_link``'s origin is the waist joint, 4 cm above the pelvis, while SMPL's spine3 is at
  the chest (30 cm up): the points do not correspond, so the torso gets an orientation task only.
- The G1 foot body (``*_ankle_roll_link``) has its origin at the ankle, so it follows SMPL's *ankle*
  joint (not the ``*_foot`` toe joint). The G1 ankle sits :attr:`Calibration.ankle_height` =
  3.5 cm above a flat sole, a neutral SMPL ankle about 7.7 cm; the vertical root scaling below maps
  one onto the other.

Rest poses and offsets. Both skeletons are compared in a common *matching pose* in the Z-up world
facing +x: SMPL's rest T-pose (every joint orientation is :data:`Y_UP_TO_Z_UP`) and the G1 in
:func:`g1_matching_pose` (the zero pose with the arms raised sideways and straight: shoulder roll
+-pi/2, elbows pi/2). From it, once per model (:func:`calibrate`):

- orientation offsets ``O_b = R_smpl_rest^T R_g1_match(b)``, so that the target of G1 body b is
  ``R_smpl_j(t) O_b``: the human in the T-pose asks for the G1's matching pose, and a human joint
  rotating by dR (world) asks the G1 body to rotate by the same dR;
- per-body scale factors (:func:`bone_scale_factors`): the length of the G1 segment from the
  scale parent to the body over the length of the SMPL segment (used for every key that
  :attr:`RetargetConfig.scale_factors` does not override);
- position offsets for the hips and shoulders (``c_b``, in the pelvis / spine3 frame): what is left
  of the G1 rest offset after scaling the SMPL one (a few cm; the G1's shoulders sit lower and wider
  than a scaled human's). Elsewhere bones are parallel enough that the factor alone fits.

Scaling (done in :mod:`generation.retarget.ik`): the scaled position of body b is
``p'_b = p'_parent + s_b (p_b - p_parent) + R_frame c_b``, i.e. GMR's root-relative per-body scaling
applied segment by segment (with one factor for all bodies it *is* root-relative scaling), so every
target is at a G1-reachable distance from its parent. ``s_b = factor_b * (H_neutral / H_human)``
with the human height from :func:`human_height` (1 for the neutral skeleton, which every
:class:`SMPLMotion` uses). The root: horizontally ``root_horizontal_scale`` (the leg factor, so that
a planted human foot stays planted), vertically ``root_vertical_scale`` = G1 pelvis-above-ankle
height over the human's, about the human's flat-stance ankle height, which lands on the G1's. The
feet heights are scaled about the floor the same way (not down the leg chain, whose G1 thigh/shin
proportions would lift a scaled foot in a deep squat), so a flat human stance foot is a flat G1 one.

Why not GMR's ``(human height / 1.8 m) x (0.9 legs, 0.8 arms)`` verbatim: for this G1 and the
neutral skeleton it puts the scaled pelvis 5 cm above the G1's straight-leg height and raised hands
11 cm beyond the G1's reach (the G1's torso is short: 0.29 m pelvis-to-shoulder against a scaled
0.36-0.40 m), so the feet and wrists could not meet the 5 cm error target. The height ratio is
also inverted here on purpose: a taller human is scaled *down* more.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP
from zerowbc_envs.robots.g1 import FOOT_BODIES, G1Indices
from zerowbc_envs.robots.g1_data import JOINT_NAMES

# The head joint sits about this far below the crown, and the sole this far below SMPL's foot
# (toe-base) joint: assumptions that only enter the reported height, not the scaling (a ratio).
HEAD_TO_CROWN_M = 0.12
FOOT_JOINT_TO_SOLE_M = 0.02
# Joints whose chain (ankle up to head) measures a skeleton's size for the height ratio.
_HEIGHT_CHAIN = ("left_ankle", "left_knee", "left_hip", "pelvis", "spine1", "spine2", "spine3", "neck", "head")


@dataclass(frozen=True)
class BodyCorrespondence:
    """One SMPL joint and the G1 bodies that follow it (see the module table)."""

    key: str
    smpl_joint: str
    position_body: str | None  # None: orientation only
    orientation_body: str
    scale_parent: str | None  # key of the parent in the scaling tree; None for the root
    group: str  # body group of the quality report

    @property
    def joint_index(self) -> int:
        return skeleton.index(self.smpl_joint)


def _sided(side: str) -> tuple[BodyCorrespondence, ...]:
    return (
        BodyCorrespondence(f"{side}_hip", f"{side}_hip", f"{side}_hip_roll_link", f"{side}_hip_yaw_link",
                           "pelvis", "hips"),
        BodyCorrespondence(f"{side}_knee", f"{side}_knee", f"{side}_knee_link", f"{side}_knee_link",
                           f"{side}_hip", "knees"),
        BodyCorrespondence(f"{side}_foot", f"{side}_ankle", f"{side}_ankle_roll_link", f"{side}_ankle_roll_link",
                           f"{side}_knee", "feet"),
        BodyCorrespondence(f"{side}_shoulder", f"{side}_shoulder", f"{side}_shoulder_roll_link",
                           f"{side}_shoulder_yaw_link", "pelvis", "shoulders"),
        BodyCorrespondence(f"{side}_elbow", f"{side}_elbow", f"{side}_elbow_link", f"{side}_elbow_link",
                           f"{side}_shoulder", "elbows"),
        BodyCorrespondence(f"{side}_wrist", f"{side}_wrist", f"{side}_wrist_yaw_link", f"{side}_wrist_yaw_link",
                           f"{side}_elbow", "wrists"),
    )


CORRESPONDENCE: tuple[BodyCorrespondence, ...] = (
    BodyCorrespondence("pelvis", "pelvis", "pelvis", "pelvis", None, "root"),
    BodyCorrespondence("torso", "spine3", None, "torso_link", "pelvis", "torso"),
    *_sided("left"),
    *_sided("right"),
)
KEYS: tuple[str, ...] = tuple(c.key for c in CORRESPONDENCE)
BY_KEY: dict[str, BodyCorrespondence] = {c.key: c for c in CORRESPONDENCE}
FOOT_KEYS: tuple[str, str] = ("left_foot", "right_foot")
# g_inter's five bodies (root, left wrist, right wrist, left foot, right foot) as keys.
INTERACTION_KEYS: tuple[str, ...] = ("pelvis", "left_wrist", "right_wrist", "left_foot", "right_foot")
# Bodies whose rest offset is corrected in the frame of this human joint (see the module docstring).
OFFSET_FRAMES: dict[str, str] = {
    "left_hip": "pelvis", "right_hip": "pelvis", "left_shoulder": "spine3", "right_shoulder": "spine3",
}

# Joints the position tasks hardly constrain: the upper-arm twist and the wrist (the hand is not among
# the 22 joints). Left free, the twist wanders into joint limits, where a raised arm gets stuck.
TWIST_JOINTS: tuple[str, ...] = tuple(
    f"{side}_{joint}_joint" for side in ("left", "right")
    for joint in ("shoulder_yaw", "wrist_roll", "wrist_pitch", "wrist_yaw")
)


@dataclass(frozen=True)
class TaskWeights:
    """mink task costs (the residual is cost x error, error in m and rad); 0 switches a part off."""

    position: float
    orientation: float

    def __post_init__(self) -> None:
        if not (self.position >= 0 and self.orientation >= 0):
            raise ValueError(f"task costs must be >= 0, got {self}")


def _weights(**per_group: tuple[float, float]) -> dict[str, TaskWeights]:
    out = {}
    for c in CORRESPONDENCE:
        position, orientation = per_group[c.group]
        out[c.key] = TaskWeights(position, orientation)
    return out


def default_weights() -> dict[str, TaskWeights]:
    """One weighted stage: root and feet heavy (GMR's first stage), then wrists, then the rest.

    Orientation costs are low for the hips and knees and zero for the shoulders and elbows: SMPL
    spreads the arm's twists over shoulder, elbow and wrist differently from the G1 (forearm
    pronation is the G1's wrist roll), and on raised arms those targets pulled the IK into a
    contorted branch at the shoulder limits; the wrist (hand) orientation alone fixes the twist.
    """
    return _weights(root=(10.0, 5.0), torso=(0.0, 3.0), hips=(1.0, 0.3), knees=(2.0, 0.3), feet=(10.0, 3.0),
                    shoulders=(2.0, 0.0), elbows=(3.0, 0.0), wrists=(8.0, 0.5))


@dataclass(frozen=True)
class RetargetConfig:
    """Everything that shapes a retargeting, with the defaults used by the CLI and the tests.

    Scaling
      ``scale_factors``: per key, the factor of its segment from the scale parent; keys left out
      take :func:`bone_scale_factors` of the model (the G1/SMPL segment length ratios: hips
      1.54-1.56, knees 0.80-0.81, feet 0.79, shoulders 0.66, elbows 0.71-0.72, wrists 0.72-0.74 for
      the built-in G1; the neutral skeleton is slightly asymmetric). ``root_horizontal_scale`` /
      ``root_vertical_scale``: the pelvis translation factors (None: the mean thigh/shin factor
      0.80, so planted feet stay planted; and the G1/human pelvis-above-ankle height ratio 0.87,
      from :func:`calibrate`). All of them are divided by the human's height over the neutral one.
    IK (mink, daqp)
      ``weights``: per key task costs (:func:`default_weights`). ``max_iterations`` Gauss-Newton
      steps per frame, stopping early when the weighted RMS position error improves by less than
      ``tolerance`` (m), GMR's rule; each frame starts from the previous solution. ``damping``:
      Levenberg-Marquardt damping; ``posture_cost``: pull towards the default pose (regularizes
      DoFs no task sees; tiny); ``twist_posture_cost`` replaces it on :data:`TWIST_JOINTS`.
      ``temporal_cost``: per hinge joint, a pull towards the previous frame's solution (a posture
      task whose target moves with the motion), the temporal regularization that keeps an
      unconverged or ambiguous solve from chattering between frames; 0 switches it off. Joint
      limits are hard (mink ConfigurationLimit), and so is ``max_joint_speed`` (rad/s): no joint
      moves more than that times the frame time from one frame to the next, so an unreachable
      target cannot make the IK flip branches within a frame.
    Ground contact
      A human foot is in contact when its scaled ankle is less than ``contact_height`` (m) above the
      flat-foot ankle height and moves slower than ``contact_speed`` (m/s) horizontally; contact
      phases shorter than ``min_contact_frames`` are dropped, gaps up to ``max_gap_frames`` filled.
      During contact the G1 foot is pinned (flat, at the phase's mean position and heading) with its
      costs multiplied by ``pin_cost_scale``; targets blend into and out of a pin over
      ``blend_frames``. Afterwards the root height is shifted per frame so that the lowest stance
      contact point is on the floor (interpolated between contacts, Gaussian-smoothed with
      ``ground_smoothing_frames``), and frames whose stance foot still strays more than
      ``repair_tolerance`` (m) from its pin are re-solved.
    Output: ``fps`` (the human motion is resampled to it before the IK).
    """

    fps: float = 50.0
    scale_factors: dict[str, float] = field(default_factory=dict)
    root_horizontal_scale: float | None = None
    root_vertical_scale: float | None = None
    weights: dict[str, TaskWeights] = field(default_factory=default_weights)
    max_iterations: int = 10
    tolerance: float = 1e-3
    damping: float = 1e-3
    posture_cost: float = 1e-2
    twist_posture_cost: float = 0.1
    temporal_cost: float = 1.0
    solver: str = "daqp"
    max_joint_speed: float = 12.0
    contact_height: float = 0.03
    contact_speed: float = 0.3
    min_contact_frames: int = 3
    max_gap_frames: int = 2
    pin_cost_scale: float = 4.0
    blend_frames: int = 4
    ground_smoothing_frames: float = 2.0
    repair_tolerance: float = 0.005

    def __post_init__(self) -> None:
        unknown = sorted(set(self.scale_factors) - set(KEYS))
        if unknown:
            raise ValueError(f"scale_factors has unknown keys {unknown}; keys are {list(KEYS)}")
        missing = sorted(set(KEYS) - set(self.weights))
        if missing:
            raise ValueError(f"weights lacks {missing}")
        for key, value in self.scale_factors.items():
            if not value > 0:
                raise ValueError(f"scale factor {key!r} must be > 0, got {value}")
        for name in ("root_horizontal_scale", "root_vertical_scale"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be > 0 or None, got {value}")
        positive = ("fps", "tolerance", "max_joint_speed", "contact_height", "contact_speed", "pin_cost_scale")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        for name in ("damping", "posture_cost", "twist_posture_cost", "temporal_cost", "ground_smoothing_frames",
                     "repair_tolerance"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("min_contact_frames", "max_gap_frames", "blend_frames"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


# ---------------------------------------------------------------------------- rest poses
def smpl_rest_positions() -> np.ndarray:
    """(22, 3) neutral rest (T-pose) joint positions in the Z-up world, facing +x, pelvis at the origin."""
    rest = skeleton.rest_joint_positions() @ Y_UP_TO_Z_UP.T
    return rest - rest[0]


def g1_matching_pose() -> np.ndarray:
    """(29,) G1 joint angles matching SMPL's T-pose: zero pose, arms sideways (roll +-pi/2), elbows straight."""
    q = np.zeros(len(JOINT_NAMES))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        q[JOINT_NAMES.index(f"{side}_shoulder_roll_joint")] = sign * math.pi / 2
        q[JOINT_NAMES.index(f"{side}_elbow_joint")] = math.pi / 2
    return q


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` measures on a G1 model against the neutral SMPL skeleton."""

    orientation_offsets: dict[str, np.ndarray]  # key -> (3, 3) O_b
    position_offsets: dict[str, np.ndarray]  # key -> (3,) c_b in the OFFSET_FRAMES joint's rest frame
    scale_factors: dict[str, float]  # bone_scale_factors
    ankle_height: float  # G1 ankle_roll origin above the floor with a flat foot (m)
    pelvis_height: float  # G1 pelvis above the floor in the zero pose, feet flat (m)
    vertical_scale: float  # G1 / human pelvis-above-ankle height
    horizontal_scale: float  # mean thigh and shin factor
    foot_spheres: tuple[np.ndarray, np.ndarray]  # per foot (FOOT_BODIES order) (P, 3) sphere centres, body frame
    foot_radius: float  # radius of the foot contact spheres (m)


def _g1_pose(model: mujoco.MjModel, joint_pos: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    indices = G1Indices.from_model(model)
    data.qpos[indices.root_qpos] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    data.qpos[indices.joint_qpos] = joint_pos
    mujoco.mj_kinematics(model, data)
    return data


def _body(model: mujoco.MjModel, name: str) -> int:
    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if index < 0:
        raise KeyError(f"model has no body {name!r}")
    return index


def foot_contact_spheres(model: mujoco.MjModel) -> list[tuple[np.ndarray, float]]:
    """Per foot body (FOOT_BODIES order): (P, 3) centres in the body frame and the radius of its
    colliding spheres (the G1's four foot contact points)."""
    out = []
    for foot in FOOT_BODIES:
        body = _body(model, foot)
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_contype[g]
                 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
        if not geoms:
            raise ValueError(f"G1 foot {foot!r} has no colliding spheres; foot contact points are undefined")
        radius = {float(model.geom_size[g, 0]) for g in geoms}
        if len(radius) != 1:
            raise ValueError(f"foot {foot!r} spheres have different radii {sorted(radius)}")
        out.append((model.geom_pos[geoms].copy(), radius.pop()))
    return out


def bone_scale_factors(model: mujoco.MjModel) -> dict[str, float]:
    """Per key: |G1 segment| / |SMPL segment| from the scale parent, in the matching pose (root and torso: 1)."""
    data = _g1_pose(model, g1_matching_pose())
    rest = smpl_rest_positions()
    factors = {}
    for c in CORRESPONDENCE:
        if c.scale_parent is None or c.position_body is None:
            factors[c.key] = 1.0
            continue
        parent = BY_KEY[c.scale_parent]
        g1 = np.linalg.norm(data.xpos[_body(model, c.position_body)] - data.xpos[_body(model, parent.position_body)])
        human = np.linalg.norm(rest[c.joint_index] - rest[parent.joint_index])
        factors[c.key] = float(g1 / human)
    return factors


@functools.lru_cache(maxsize=4)
def calibrate(model: mujoco.MjModel) -> Calibration:
    """Measure the offsets, factors and foot geometry of ``model`` (cached per model)."""
    data = _g1_pose(model, g1_matching_pose())
    rest = smpl_rest_positions()
    factors = bone_scale_factors(model)
    rest_rotation = Y_UP_TO_Z_UP  # every SMPL joint's world orientation in the Z-up T-pose
    orientation_offsets = {
        c.key: rest_rotation.T @ data.xmat[_body(model, c.orientation_body)].reshape(3, 3) for c in CORRESPONDENCE
    }
    position_offsets = {}
    for key in OFFSET_FRAMES:
        c = BY_KEY[key]
        parent = BY_KEY[c.scale_parent]
        g1 = data.xpos[_body(model, c.position_body)] - data.xpos[_body(model, parent.position_body)]
        human = rest[c.joint_index] - rest[parent.joint_index]
        # In the frame joint's own frame, whose world orientation in the T-pose is rest_rotation.
        position_offsets[key] = rest_rotation.T @ (g1 - factors[key] * human)
    spheres = foot_contact_spheres(model)
    radius = spheres[0][1]
    ankle_height = float(radius - spheres[0][0][:, 2].min())
    zero = _g1_pose(model, np.zeros(len(JOINT_NAMES)))
    pelvis = zero.xpos[_body(model, "pelvis")]
    ankle = zero.xpos[_body(model, FOOT_BODIES[0])]
    pelvis_height = float(pelvis[2] - ankle[2] + ankle_height)
    human_pelvis_above_ankle = rest[0, 2] - 0.5 * (rest[skeleton.index("left_ankle"), 2]
                                                   + rest[skeleton.index("right_ankle"), 2])
    vertical = float((pelvis[2] - ankle[2]) / human_pelvis_above_ankle)
    horizontal = float(np.mean([factors[k] for k in ("left_knee", "left_foot", "right_knee", "right_foot")]))
    return Calibration(
        orientation_offsets=orientation_offsets, position_offsets=position_offsets, scale_factors=factors,
        ankle_height=ankle_height, pelvis_height=pelvis_height, vertical_scale=vertical, horizontal_scale=horizontal,
        foot_spheres=(spheres[0][0], spheres[1][0]), foot_radius=radius,
    )


# ---------------------------------------------------------------------------- human size
def _chain_length(joints: np.ndarray) -> np.ndarray:
    """(...,) summed bone lengths along :data:`_HEIGHT_CHAIN` of (..., 22, 3) positions."""
    ids = [skeleton.index(name) for name in _HEIGHT_CHAIN]
    bones = joints[..., ids[1:], :] - joints[..., ids[:-1], :]
    return np.linalg.norm(bones, axis=-1).sum(axis=-1)


def neutral_height() -> float:
    """Standing height of the neutral skeleton: head joint to sole plus :data:`HEAD_TO_CROWN_M`."""
    rest = smpl_rest_positions()
    sole = min(rest[skeleton.index("left_foot"), 2], rest[skeleton.index("right_foot"), 2]) - FOOT_JOINT_TO_SOLE_M
    return float(rest[skeleton.index("head"), 2] - sole + HEAD_TO_CROWN_M)


def human_height(joints: np.ndarray) -> float:
    """Height estimate (m) of the person in (T, 22, 3) joint positions: the neutral height times the
    ratio of their ankle-to-head bone chain (median over frames) to the neutral skeleton's.

    Bone lengths do not depend on the pose, so this works on any motion; an :class:`SMPLMotion`
    (neutral skeleton) gives :func:`neutral_height` exactly.
    """
    joints = np.asarray(joints, dtype=np.float64)
    ratio = float(np.median(_chain_length(joints))) / float(_chain_length(smpl_rest_positions()))
    return neutral_height() * ratio


__all__ = [
    "BY_KEY", "CORRESPONDENCE", "FOOT_KEYS", "INTERACTION_KEYS", "KEYS", "BodyCorrespondence", "Calibration",
    "RetargetConfig", "TaskWeights", "bone_scale_factors", "calibrate",
    "default_weights", "foot_contact_spheres", "g1_matching_pose", "human_height", "neutral_height",
    "smpl_rest_positions",
]
