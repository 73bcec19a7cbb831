"""The analytic body solver: torso forward kinematics, pelvis lowering for reach, two-link IK for
legs and arms, and the carried box's trajectory."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from generation.data import quality
from generation.data.paths import axis_rotation, minjerk, planar, rot_x, rot_y, rot_z, two_link_ik, unit, wrap
from generation.data.procedural.arms import ArmContext, ArmMode
from generation.data.procedural.body import (
    _REST,
    ANKLE,
    ANKLE_SOLE,
    ARM_LENGTH,
    COLLAR,
    ELBOW,
    ELBOW_HINGE,
    HIP,
    KNEE,
    KNEE_HINGE,
    LEG_LENGTH,
    LEG_REACH,
    NECK,
    SHOULDER,
    SPINE,
    SPINE_SHARE,
    WRIST,
    BodyStyle,
    _toe_offset,
)
from generation.data.procedural.timeline import Timeline
from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP
from zerowbc_envs.utils import rotations as rot


def _pelvis_rotation(ch: dict[str, np.ndarray]) -> np.ndarray:
    return (rot_z(ch["heading"] + ch["yaw_osc"]) @ Y_UP_TO_Z_UP @ rot_x(ch["pitch"]) @ rot_z(-ch["roll"]))


def torso_forward_kinematics(ch: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local rotations (T, 22, 3, 3) of the pelvis, spine, neck and collars (others identity), and the
    resulting global orientations and positions (T, 22, ...) of all joints with straight limbs."""
    t = len(ch["heading"])
    local = np.broadcast_to(np.eye(3), (t, 22, 3, 3)).copy()
    local[:, 0] = _pelvis_rotation(ch)
    for joint, share in zip(SPINE, SPINE_SHARE, strict=True):
        local[:, joint] = (rot_x(ch["spine_flex"] * share) @ rot_y(ch["spine_twist"] * share)
                           @ rot_z(-ch["spine_side"] * share))
    neck_pitch = ch["neck_pitch"] - 0.45 * (ch["pitch"] + ch["spine_flex"])
    local[:, NECK] = rot_x(neck_pitch) @ rot_y(ch["neck_yaw"] - 0.5 * ch["spine_twist"])
    glob, pos = _forward(local, ch["pelvis"])
    return local, glob, pos


@numba.njit(cache=True, nogil=True)
def _forward_kernel(local: np.ndarray, pelvis: np.ndarray, parents: np.ndarray, rest: np.ndarray,
                    glob: np.ndarray, pos: np.ndarray) -> None:
    for t in range(local.shape[0]):
        glob[t, 0] = local[t, 0]
        pos[t, 0] = pelvis[t]
        for j in range(1, local.shape[1]):
            p = parents[j]
            for a in range(3):
                for b in range(3):
                    glob[t, j, a, b] = (glob[t, p, a, 0] * local[t, j, 0, b] + glob[t, p, a, 1] * local[t, j, 1, b]
                                        + glob[t, p, a, 2] * local[t, j, 2, b])
                pos[t, j, a] = (pos[t, p, a] + glob[t, p, a, 0] * rest[j, 0] + glob[t, p, a, 1] * rest[j, 1]
                                + glob[t, p, a, 2] * rest[j, 2])


_PARENTS = np.asarray(skeleton.PARENTS, dtype=np.int64)


def _forward(local: np.ndarray, pelvis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global orientations (T, 22, 3, 3) and positions (T, 22, 3) from local rotations and the pelvis path.

    Compiled: numpy's stacked 3x3 products take 2.5 ms for a 300-frame clip, this kernel 0.25 ms.
    """
    local = np.ascontiguousarray(local, dtype=np.float64)
    glob = np.empty_like(local)
    pos = np.empty(local.shape[:2] + (3,))
    _forward_kernel(local, np.ascontiguousarray(pelvis, dtype=np.float64), _PARENTS, _REST, glob, pos)
    return glob, pos


def _foot_soles(ch: dict[str, np.ndarray]) -> np.ndarray:
    """(T, 2) planned sole height of each foot (the lower of its heel-side ankle and its toe joint)."""
    out = np.empty(ch["foot_yaw"].shape)
    for side in range(2):
        toe_z = ch["ankle"][:, side, 2] + _toe_offset(side, ch["foot_yaw"][:, side], ch["foot_pitch"][:, side])[:, 2]
        out[:, side] = np.minimum(ch["ankle"][:, side, 2] - ANKLE_SOLE[side], toe_z - quality.TOE_SOLE_HEIGHT)
    return out


def _lower_pelvis_for_reach(ch: dict[str, np.ndarray], fps: float, reach: float = LEG_REACH) -> np.ndarray:
    """Pelvis heights lowered (smoothly) wherever a leg could not reach its planned ankle position."""
    r0 = _pelvis_rotation(ch)
    z = ch["pelvis"][:, 2].copy()
    limit = np.full_like(z, np.inf)
    soles = _foot_soles(ch)
    for side in range(2):
        hip = np.einsum("tij,j->ti", r0, _REST[HIP[side]])
        horizontal = ch["ankle"][:, side, :2] - (ch["pelvis"][:, :2] + hip[:, :2])
        span = (reach * LEG_LENGTH[side]) ** 2 - np.sum(horizontal**2, axis=1)
        side_limit = ch["ankle"][:, side, 2] + np.sqrt(np.maximum(span, 0.0)) - hip[:, 2]
        # Only feet on (or about to touch) the floor bind; a swing foot may pass a little short.
        side_limit[soles[:, side] > 0.02] = np.inf
        limit = np.minimum(limit, side_limit)
    deficit = np.maximum(z - limit, 0.0)
    if not np.any(deficit > 0):
        return z
    window = 2 * int(round(0.07 * fps)) + 1
    drop = 1.05 * gaussian_filter1d(maximum_filter1d(deficit, size=window), 0.05 * fps, mode="nearest")
    return z - np.maximum(drop, deficit)


def _arm_targets(ctx: ArmContext, schedule: list[tuple[int, int, ArmMode]]) -> tuple[np.ndarray, np.ndarray]:
    frames = np.arange(len(ctx.t))
    weights = np.zeros((len(schedule), len(frames)))
    weights[0] = 1.0
    for i, (start, blend, _) in enumerate(schedule[1:], start=1):
        ramp = minjerk((frames - start + 1) / max(blend, 1))
        weights[:i] *= 1 - ramp
        weights[i] = ramp
    targets = np.zeros((len(frames), 2, 3))
    poles = np.zeros_like(targets)
    for w, (_, _, mode) in zip(weights, schedule, strict=True):
        if not np.any(w > 0):
            continue
        tgt, pol = mode(ctx)
        targets += w[:, None, None] * tgt
        poles += w[:, None, None] * unit(pol)
    return targets, poles


@dataclass
class SolvedBody:
    pose: np.ndarray  # (T, 66)
    trans: np.ndarray  # (T, 3)
    channels: dict[str, np.ndarray]
    ankle_error: float  # max distance (m) between planned and reached ankles
    wrist_error: float  # max distance (m) between wrist targets and reached wrists
    box_center: np.ndarray | None = None
    box_yaw: np.ndarray | None = None


def solve_body(tl: Timeline) -> SolvedBody:
    """Finish the channels (smoothing, reach) and pose every joint: FK for the trunk, IK for the limbs."""
    ch = tl.channels()
    fps = tl.fps
    ch["heading"] = np.unwrap(ch["heading"])
    # Light smoothing of the pelvis and trunk (sigma in seconds); feet stay exact.
    for name, sigma in (("pelvis", 0.05), ("heading", 0.05), ("yaw_osc", 0.067), ("pitch", 0.067), ("roll", 0.067),
                        ("spine_flex", 0.067), ("spine_twist", 0.067), ("spine_side", 0.067), ("neck_pitch", 0.067),
                        ("neck_yaw", 0.067)):
        ch[name] = gaussian_filter1d(ch[name], sigma * fps, axis=0, mode="nearest")
    ch["pelvis"][:, 2] = _lower_pelvis_for_reach(ch, fps)
    local, glob, pos = torso_forward_kinematics(ch)
    t = np.arange(len(ch["heading"])) / fps
    r0 = local[:, 0]

    # Legs. An airborne foot the leg cannot reach (just after toe-off) is reached towards.
    airborne = _foot_soles(ch) > 0.02
    for side in range(2):
        hip = pos[:, HIP[side]]
        rel = ch["ankle"][:, side] - hip
        dist = np.linalg.norm(rel, axis=-1, keepdims=True)
        scale = np.where(airborne[:, side, None], np.minimum(1.0, LEG_REACH * LEG_LENGTH[side] / dist), 1.0)
        ch["ankle"][:, side] = hip + rel * scale
        target = np.einsum("tji,tj->ti", r0, ch["ankle"][:, side] - hip)
        foot_fwd = np.stack((np.cos(ch["foot_yaw"][:, side]), np.sin(ch["foot_yaw"][:, side]), 0 * t), -1)
        pole = np.einsum("tji,tj->ti", r0, foot_fwd)
        hip_rot, knee = two_link_ik(_REST[KNEE[side]], _REST[ANKLE[side]], KNEE_HINGE, target, pole)
        knee_rot = axis_rotation(KNEE_HINGE, knee)
        foot_glob = rot_z(ch["foot_yaw"][:, side]) @ Y_UP_TO_Z_UP @ rot_x(ch["foot_pitch"][:, side])
        shin = r0 @ hip_rot @ knee_rot
        relax = ch["foot_relax"][:, side]
        if np.any(relax > 0):
            relaxed = rot.matrix_to_quat(shin @ rot_x(ch["foot_point"][:, side]))
            planned = rot.matrix_to_quat(foot_glob)
            foot_glob = rot.quat_to_matrix(rot.quat_slerp(planned, relaxed, relax))
        local[:, HIP[side]] = hip_rot
        local[:, KNEE[side]] = knee_rot
        local[:, ANKLE[side]] = np.swapaxes(shin, -1, -2) @ foot_glob

    # Arms (targets may depend on the box, which rides on the finished pelvis).
    box_center, box_heading = _box_trajectory(tl, ch)
    ctx = ArmContext(t=t, channels=ch, shoulder=pos[:, list(SHOULDER)], swing=_swing_signal(ch, tl.style, fps),
                     box_center=box_center, box_heading=box_heading, grasp_local=tl.box_grasp)
    targets, poles = _arm_targets(ctx, tl.arm_schedule)
    # A target out of reach (mid-blend, before the trunk has bent far enough) is reached towards.
    rel = targets - ctx.shoulder
    dist = np.linalg.norm(rel, axis=-1, keepdims=True)
    cap = 0.995 * ARM_LENGTH[None, :, None]
    targets = ctx.shoulder + rel * np.minimum(1.0, cap / np.maximum(dist, 1e-9))
    for side in range(2):
        collar = glob[:, COLLAR[side]]
        target = np.einsum("tji,tj->ti", collar, targets[:, side] - pos[:, SHOULDER[side]])
        pole = np.einsum("tji,tj->ti", collar, poles[:, side])
        shoulder_rot, elbow = two_link_ik(_REST[ELBOW[side]], _REST[WRIST[side]], ELBOW_HINGE[side], target, pole)
        local[:, SHOULDER[side]] = shoulder_rot
        local[:, ELBOW[side]] = axis_rotation(ELBOW_HINGE[side], elbow)

    glob, pos = _forward(local, ch["pelvis"])
    ankle_error = float(np.max(np.linalg.norm(pos[:, list(ANKLE)] - ch["ankle"], axis=-1)))
    wrist_errors = np.linalg.norm(pos[:, list(WRIST)] - targets, axis=-1)
    wrist_error = float(np.max(wrist_errors))
    pose = rot.quat_to_axis_angle(rot.matrix_to_quat(local)).reshape(len(t), -1)
    trans = ch["pelvis"] - _REST[0]
    box_yaw = None if box_heading is None else box_heading + tl.box_yaw_offset
    return SolvedBody(pose, trans, ch, ankle_error, wrist_error, box_center, box_yaw)


def _swing_signal(ch: dict[str, np.ndarray], style: BodyStyle, fps: float) -> np.ndarray:
    """Arm swing drive in [-1, 1]: how far the left foot is ahead of the right, a little delayed."""
    fwd = np.stack((np.cos(ch["heading"]), np.sin(ch["heading"])), -1)
    ahead = np.sum((ch["ankle"][:, 0, :2] - ch["ankle"][:, 1, :2]) * fwd, axis=-1) / max(style.step_length, 0.3)
    return gaussian_filter1d(np.clip(ahead, -1.0, 1.0), 0.1 * fps, mode="nearest")


def _box_trajectory(tl: Timeline, ch: dict[str, np.ndarray]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Box centre (T, 3) and heading-aligned yaw (T,) from the box phases and the finished pelvis."""
    if not tl.box:
        return None, None
    n = len(ch["heading"])
    heading = ch["heading"]
    carry = ch["pelvis"] + planar(heading, np.broadcast_to(tl.box_carry, (n, 3)))
    center = np.zeros((n, 3))
    yaw = np.zeros(n)
    frames = np.arange(n)
    for phase in tl.box:
        span = (frames >= phase.start) & (frames <= phase.stop)
        if phase.kind == "rest":
            center[span] = phase.center
            yaw[span] = phase.heading
        elif phase.kind == "carry":
            center[span] = carry[span]
            yaw[span] = heading[span]
        else:
            u = minjerk((frames[span] - phase.start) / max(phase.stop - phase.start, 1))
            if phase.kind == "put":
                u = 1 - u
            yaw_floor = heading[span] + wrap(phase.heading - heading[span])
            center[span] = (1 - u)[:, None] * phase.center + u[:, None] * carry[span]
            yaw[span] = (1 - u) * yaw_floor + u * heading[span]
    return center, yaw
