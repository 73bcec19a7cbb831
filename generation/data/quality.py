"""Plausibility checks for human motions: foot contacts and skating, floor penetration, joint limits, jerk, gait.

All checks read the neutral-skeleton forward kinematics of an :class:`SMPLMotion` in the Z-up
world (positions (T, 22, 3) in metres). They serve the procedural generator's tests and can
screen any motion (generated, retargeted, loaded) before it enters the dataset.

Foot model. SMPL's foot joints sit above the sole: the ankle joint and the foot (toe-base) joint.
With the neutral body standing on flat ground the foot joints lie :data:`TOE_SOLE_HEIGHT` (2.5 cm)
above the floor and the ankles higher by their rest drop to the foot joint (about 5.6 cm left and
4.8 cm right in the neutral skeleton, so 8.1 / 7.3 cm). A point's *sole height* is its height minus
that offset; a foot's height is the lower of its two points.

Contacts and skating. A foot is in contact while its lowest point is below :data:`CONTACT_HEIGHT`
and slower than :data:`CONTACT_SPEED`; its slide in a contact phase is the horizontal distance that
lowest point travels (so a heel rise about the planted toe is not a slide, a dragged foot is).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion, forward_kinematics

FOOT_JOINTS = ((skeleton.index("left_ankle"), skeleton.index("left_foot")),
               (skeleton.index("right_ankle"), skeleton.index("right_foot")))
FOOT_NAMES = ("left", "right")
TOE_SOLE_HEIGHT = 0.025
_REST = skeleton.rest_joint_positions()
# (2 feet, 2 points) heights of the ankle and foot joints above the sole in the rest pose.
SOLE_OFFSETS = np.array([[TOE_SOLE_HEIGHT + _REST[a, 1] - _REST[f, 1], TOE_SOLE_HEIGHT] for a, f in FOOT_JOINTS])

CONTACT_HEIGHT = 0.05  # m of sole clearance
CONTACT_SPEED = 0.3  # m/s (1 cm per frame at 30 fps)
WALKING_STEP = 0.35  # m between opposite footfalls: shorter steps (turning, shuffling) are not gait

# Approximate human ranges of motion (degrees; AAOS-style tables), in SMPL's local joint frames
# (x: the body's left, y: up, z: forward at rest). Legs, spine, neck, head, wrists and feet use intrinsic
# Euler angles 'XZY' (x: flexion-extension, z: ab-adduction / side bend, y: rotation about the vertical
# bone); elbows use 'YZX' (y: flexion, x: pronation about the horizontal bone). Signs: hip flexion is
# negative x, knee flexion positive x, ankle plantarflexion positive x, spine forward flexion positive x,
# left elbow flexion negative y and right positive y; left abduction is +z, right -z. Hip flexion goes to
# 130 (knee bent), ankle dorsiflexion to 35 (weight bearing, as in a squat or a long stride).
EULER_LIMITS: dict[str, tuple[str, tuple[tuple[float, float], ...]]] = {
    "left_hip": ("XZY", ((-130, 30), (-30, 50), (-45, 45))),
    "right_hip": ("XZY", ((-130, 30), (-50, 30), (-45, 45))),
    "left_knee": ("XZY", ((0, 150), (-10, 10), (-20, 20))),
    "right_knee": ("XZY", ((0, 150), (-10, 10), (-20, 20))),
    "left_ankle": ("XZY", ((-35, 50), (-25, 25), (-30, 30))),
    "right_ankle": ("XZY", ((-35, 50), (-25, 25), (-30, 30))),
    "spine1": ("XZY", ((-20, 45), (-20, 20), (-25, 25))),
    "spine2": ("XZY", ((-20, 45), (-20, 20), (-25, 25))),
    "spine3": ("XZY", ((-20, 45), (-20, 20), (-25, 25))),
    "left_foot": ("XZY", ((-45, 45), (-20, 20), (-20, 20))),
    "right_foot": ("XZY", ((-45, 45), (-20, 20), (-20, 20))),
    "neck": ("XZY", ((-45, 50), (-35, 35), (-60, 60))),
    "head": ("XZY", ((-40, 40), (-30, 30), (-50, 50))),
    "left_collar": ("XZY", ((-30, 30), (-30, 30), (-30, 30))),
    "right_collar": ("XZY", ((-30, 30), (-30, 30), (-30, 30))),
    "left_elbow": ("YZX", ((-150, 0), (-20, 20), (-90, 90))),
    "right_elbow": ("YZX", ((0, 150), (-20, 20), (-90, 90))),
    "left_wrist": ("XZY", ((-80, 80), (-60, 60), (-80, 80))),
    "right_wrist": ("XZY", ((-80, 80), (-60, 60), (-80, 80))),
}
# Shoulders (ball joints, bone along +-x) by swing and twist: the twist about the upper-arm bone, and
# the upper arm's direction in the collar frame may point at most 60 degrees behind the frontal plane
# and at most 35 degrees across the body's midline.
SHOULDER_TWIST = 110.0
SHOULDER_BACKWARD = 60.0
SHOULDER_ACROSS = 35.0


def positions_of(motion: SMPLMotion) -> np.ndarray:
    """(T, 22, 3) Z-up joint positions of the motion."""
    return forward_kinematics(motion.to_z_up())[0]


def foot_heights(positions: np.ndarray) -> np.ndarray:
    """(T, 2, 2) sole heights of (left, right) x (ankle, foot) points."""
    idx = np.array(FOOT_JOINTS)
    return positions[:, idx, 2] - SOLE_OFFSETS


def _point_speeds(positions: np.ndarray, fps: float) -> np.ndarray:
    idx = np.array(FOOT_JOINTS)
    pts = positions[:, idx]
    if len(pts) < 2:
        return np.zeros(pts.shape[:-1])
    vel = np.gradient(pts, 1.0 / fps, axis=0)
    return np.linalg.norm(vel, axis=-1)


def foot_contacts(positions: np.ndarray, fps: float, height: float = CONTACT_HEIGHT, speed: float = CONTACT_SPEED,
                  per_point: bool = False) -> np.ndarray:
    """Contact flags from height and speed thresholds.

    Per point (T, 2, 2): the point's sole height < ``height`` and its speed < ``speed``. Per foot
    (T, 2, the default): the same test on the foot's lowest point (the toe joint once the heel is up).
    """
    heights = foot_heights(positions)
    speeds = _point_speeds(positions, fps)
    if per_point:
        return (heights < height) & (speeds < speed)
    lowest = np.argmin(heights, axis=-1)[..., None]
    low_h = np.take_along_axis(heights, lowest, axis=-1)[..., 0]
    low_v = np.take_along_axis(speeds, lowest, axis=-1)[..., 0]
    return (low_h < height) & (low_v < speed)


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs of a 1-D boolean array."""
    padded = np.concatenate(([False], flags, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[::2], edges[1::2], strict=True))


def foot_skating(positions: np.ndarray, fps: float, contacts: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per foot, the horizontal slide (m) of each contact phase: the horizontal distance the foot's lowest
    point travels while the foot is in contact (a heel rise about the planted toe does not slide).
    ``contacts`` are per-foot flags (T, 2) (computed when omitted)."""
    if contacts is None:
        contacts = foot_contacts(positions, fps)
    heights = foot_heights(positions)
    idx = np.array(FOOT_JOINTS)
    xy = positions[:, idx, :2]  # (T, 2 feet, 2 points, 2)
    out = {}
    for foot, name in enumerate(FOOT_NAMES):
        lowest = np.argmin(heights[:, foot], axis=-1)
        slides = []
        for start, stop in _runs(contacts[:, foot]):
            frames = np.arange(start, stop - 1)
            step = xy[frames + 1, foot, lowest[frames]] - xy[frames, foot, lowest[frames]]
            slides.append(float(np.linalg.norm(step, axis=-1).sum()))
        out[name] = np.array(slides)
    return out


def floor_penetration(positions: np.ndarray) -> float:
    """Depth (m, >= 0) of the lowest sole point below the floor over the whole motion."""
    return float(max(0.0, -np.min(foot_heights(positions))))


def stance_heights(positions: np.ndarray, fps: float) -> np.ndarray:
    """Lowest sole height (m) of the foot in each contact phase of either foot: ~0 when the foot is on the floor."""
    heights = foot_heights(positions).min(axis=-1)
    contacts = foot_contacts(positions, fps)
    return np.array([heights[a:b, foot].min() for foot in range(2) for a, b in _runs(contacts[:, foot])])


def joint_limit_violations(motion: SMPLMotion, tolerance: float = 0.5) -> dict[str, float]:
    """Joints outside :data:`EULER_LIMITS` or the shoulder cone: name -> worst excess (degrees)."""
    local = motion.local_rotations()
    worst: dict[str, float] = {}
    for name, (order, bounds) in EULER_LIMITS.items():
        angles = np.rad2deg(Rotation.from_matrix(local[:, skeleton.index(name)]).as_euler(order))
        low = np.array([b[0] for b in bounds])
        high = np.array([b[1] for b in bounds])
        excess = np.maximum(low - angles, angles - high).max(initial=-np.inf)
        if excess > tolerance:
            worst[name] = float(excess)
    for name, outward in (("left_shoulder", 1.0), ("right_shoulder", -1.0)):
        j = skeleton.index(name)
        rotation = Rotation.from_matrix(local[:, j])
        quat = rotation.as_quat()  # xyzw
        twist = np.rad2deg(2.0 * np.arctan2(quat[:, 0], quat[:, 3]))
        twist = (twist + 180.0) % 360.0 - 180.0
        bone = skeleton.REST_OFFSETS[skeleton.index(name.replace("shoulder", "elbow"))]
        direction = np.einsum("tij,j->ti", local[:, j], bone / np.linalg.norm(bone))
        backward = np.rad2deg(np.arcsin(np.clip(-direction[:, 2], -1, 1)))
        across = np.rad2deg(np.arcsin(np.clip(-outward * direction[:, 0], -1, 1)))
        excess = max(np.max(np.abs(twist)) - SHOULDER_TWIST, np.max(backward) - SHOULDER_BACKWARD,
                     np.max(across) - SHOULDER_ACROSS)
        if excess > tolerance:
            worst[name] = float(excess)
    return worst


def jerk(positions: np.ndarray, fps: float) -> dict[str, float]:
    """Max and mean norm (m/s^3) of the third time derivative of the joint positions (finite differences)."""
    if len(positions) < 4:
        return {"max": 0.0, "mean": 0.0}
    third = np.diff(positions, n=3, axis=0) * fps**3
    norm = np.linalg.norm(third, axis=-1)
    return {"max": float(norm.max()), "mean": float(norm.mean())}


def footfalls(positions: np.ndarray, fps: float) -> list[tuple[float, int, np.ndarray]]:
    """(time s, foot, ankle xy) of each touchdown (contact onset after a swing), in time order."""
    contacts = foot_contacts(positions, fps)
    ankle_xy = positions[:, [FOOT_JOINTS[0][0], FOOT_JOINTS[1][0]], :2]
    events = []
    for foot in range(2):
        for start, stop in _runs(contacts[:, foot]):
            if start == 0:
                continue
            events.append((start / fps, foot, ankle_xy[start:stop, foot].mean(axis=0)))
    return sorted(events, key=lambda e: e[0])


def gait_statistics(positions: np.ndarray, fps: float, max_gap: float = 1.0) -> dict[str, np.ndarray]:
    """Step lengths (m), step times (s) and stride lengths (m) of the steady part of each walking bout.

    A walking step joins consecutive footfalls of opposite feet at least :data:`WALKING_STEP` apart
    and at most ``max_gap`` seconds later; a bout is a run of walking steps; its first and last
    steps (gait initiation and termination) are left out.
    """
    falls = footfalls(positions, fps)
    bouts: list[list[int]] = []
    current: list[int] = []
    for i in range(1, len(falls)):
        (t0, f0, p0), (t1, f1, p1) = falls[i - 1], falls[i]
        walking = f0 != f1 and np.linalg.norm(p1 - p0) >= WALKING_STEP and t1 - t0 <= max_gap
        if walking:
            current = current or [i - 1]
            current.append(i)
        elif current:
            bouts.append(current)
            current = []
    if current:
        bouts.append(current)
    steps, times, strides = [], [], []
    for bout in bouts:
        steady = bout[1:-1]
        for a, b in zip(steady[:-1], steady[1:], strict=True):
            steps.append(np.linalg.norm(falls[b][2] - falls[a][2]))
            times.append(falls[b][0] - falls[a][0])
        for a, b in zip(steady[:-2], steady[2:], strict=True):
            strides.append(np.linalg.norm(falls[b][2] - falls[a][2]))
    return {"step_lengths": np.array(steps), "step_times": np.array(times), "stride_lengths": np.array(strides)}


def _cv(values: np.ndarray) -> float:
    return float(np.std(values) / np.mean(values)) if len(values) >= 2 else 0.0


def quality_report(motion: SMPLMotion) -> dict:
    """All checks in one dictionary of plain numbers (lengths m, angles degrees, jerk m/s^3)."""
    positions = positions_of(motion)
    fps = motion.fps
    skating = foot_skating(positions, fps)
    slides = np.concatenate([skating[name] for name in FOOT_NAMES])
    stance = stance_heights(positions, fps)
    limits = joint_limit_violations(motion)
    j = jerk(positions, fps)
    gait = gait_statistics(positions, fps)
    steps = gait["step_lengths"]
    return {
        "frames": motion.num_frames,
        "duration": motion.duration,
        "max_skating": float(slides.max(initial=0.0)),
        "max_skating_left": float(skating["left"].max(initial=0.0)),
        "max_skating_right": float(skating["right"].max(initial=0.0)),
        "contact_phases": len(slides),
        "min_foot_height": float(foot_heights(positions).min()),
        "floor_penetration": floor_penetration(positions),
        "max_stance_height": float(np.abs(stance).max(initial=0.0)),
        "joint_limit_violations": limits,
        "max_joint_violation": max(limits.values(), default=0.0),
        "jerk_max": j["max"],
        "jerk_mean": j["mean"],
        "steady_steps": len(steps),
        "step_length_mean": float(steps.mean()) if len(steps) else 0.0,
        "step_length_cv": _cv(steps),
        "stride_length_cv": _cv(gait["stride_lengths"]),
        "cadence": float(1.0 / gait["step_times"].mean()) if len(steps) else 0.0,
        "step_time_cv": _cv(gait["step_times"]),
    }
