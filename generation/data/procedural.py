"""Procedural SMPL human motions that perform the dataset's tasks in a given :class:`Scene`.

Entry points: :func:`generate` (scene, rng, fps) -> :class:`SMPLMotion` with a templated
instruction, and :func:`generate_with_info` (also event frames, the carried box's trajectory, IK
residuals). The generator composes small building blocks on a frame :class:`Timeline`:

* a **path planner** (:func:`plan_path`, :func:`plan_detour`): cubic Hermite curves from the
  current pose to a goal pose, a detour past an obstacle with clearance;
* a **gait generator** (:func:`walk`): footfalls every step length along the path, alternating
  feet a half step-width either side; stance feet planted flat, the heel rising about the planted
  toe before toe-off; swing feet on minimum-jerk paths, lifted early, landing flat; the pelvis
  progresses midway between the feet in double support with lateral sway, pelvic rotation and
  list; the arms swing against the legs (:func:`natural_arms`);
* **task segments**: :func:`turn` (stepping turn in place), :func:`stand` (idle sway, breathing,
  looking around), :func:`kick`, :func:`sit_down`, :func:`bend_pose` blends to grasp / lift / put
  down a box, :func:`raise_arms`, :func:`wave_arm`; the arms switch modes with minimum-jerk blends;
* an **analytic body solver** (:func:`solve_body`): the pelvis, spine and neck are posed
  directly; legs and arms by two-link inverse kinematics (:func:`two_link_ik`) on the neutral SMPL
  skeleton's rest offsets (hip-knee-ankle to the planned ankle, the knee pointing along the foot;
  shoulder-elbow-wrist to a wrist target, the elbow towards a pole), the ankle giving the planned
  foot orientation (flat in stance, relaxed with the shin in mid swing).

Every channel is continuous across segments (each segment starts from the previous one's last
frame, blends are minimum-jerk), the pelvis and trunk channels are lightly smoothed, and the
pelvis is lowered where a leg could not reach its planted foot, so stance feet do not slide.

World: Z-up, facing +x at zero heading (``up_axis='z'``); global orientation
``R_z(heading) . Y_UP_TO_Z_UP . R_x(pitch)``. In the body (SMPL) frame x is left, y up, z forward.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from generation.data import quality
from generation.data.instructions import instruction, paraphrases
from generation.data.paths import (
    Path,
    axis_rotation,
    keyframes,
    minjerk,
    plan_detour,
    plan_path,
    planar,
    rot_x,
    rot_y,
    rot_z,
    two_link_ik,
    unit,
    wrap,
)
from generation.data.scene import Pose2D, Scene
from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP, SMPLMotion
from zerowbc_envs.utils import rotations as rot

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


# --------------------------------------------------------------------------------------------
# Body parameters and the frame timeline.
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


CHANNELS: dict[str, tuple[int, ...]] = {
    "pelvis": (3,), "heading": (), "yaw_osc": (), "pitch": (), "roll": (), "spine_flex": (), "spine_twist": (),
    "spine_side": (), "neck_pitch": (), "neck_yaw": (), "ankle": (2, 3), "foot_yaw": (2,), "foot_pitch": (2,),
    "foot_relax": (2,), "foot_point": (2,),
}
# foot_pitch: planned foot pitch (toe down +) about the foot's yaw; foot_relax in [0, 1] blends the foot
# from that orientation towards the shin's (the ankle relaxed, pointed by foot_point rad) for swing feet.


@dataclass
class ArmContext:
    """What arm targets may depend on: the finished body channels and shoulder positions."""

    t: np.ndarray  # (T,) seconds
    channels: dict[str, np.ndarray]
    shoulder: np.ndarray  # (T, 2, 3) world
    swing: np.ndarray  # (T,) -1..1, +1 when the left foot is ahead
    box_center: np.ndarray | None = None  # (T, 3)
    box_heading: np.ndarray | None = None  # (T,) heading-aligned box frame yaw
    grasp_local: np.ndarray | None = None  # (2, 3) grasp points in the heading-aligned box frame


ArmMode = Callable[[ArmContext], tuple[np.ndarray, np.ndarray]]  # -> world wrist targets, world poles


@dataclass
class BoxPhase:
    kind: str  # "rest" (on the floor), "lift", "carry", "put"
    start: int
    stop: int
    center: np.ndarray | None = None  # floor pose for rest/lift/put
    heading: float = 0.0


class Timeline:
    """Frames of body channels built segment by segment; each segment starts from the last frame."""

    def __init__(self, fps: float, style: BodyStyle, start: Pose2D, rng: np.random.Generator) -> None:
        self.fps = fps
        self.style = style
        self.rng = rng
        first = {name: np.zeros((1,) + shape) for name, shape in CHANNELS.items()}
        first["pelvis"][0] = (start.x, start.y, style.stand_height)
        first["heading"][0] = start.yaw
        first["ankle"][0] = stance(start.xy, start.yaw, style.half_width)
        first["foot_yaw"][0] = start.yaw
        self.blocks: list[dict[str, np.ndarray]] = [first]
        self.arm_schedule: list[tuple[int, int, ArmMode]] = [(0, 1, natural_arms(style))]
        self.events: dict[str, int] = {}
        self.box: list[BoxPhase] = []
        self.box_grasp: np.ndarray | None = None
        self.box_yaw_offset = 0.0
        self.box_carry = np.zeros(3)

    @property
    def frames(self) -> int:
        return sum(len(b["heading"]) for b in self.blocks)

    @property
    def duration(self) -> float:
        return (self.frames - 1) / self.fps

    def last(self, name: str) -> np.ndarray:
        return np.array(self.blocks[-1][name][-1])

    def count(self, seconds: float) -> int:
        return max(1, int(round(seconds * self.fps)))

    def block(self, n: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """n new frames holding the last values, and their times (s) after the last frame."""
        data = {name: np.repeat(self.last(name)[None], n, axis=0) for name in CHANNELS}
        return data, np.arange(1, n + 1) / self.fps

    def append(self, data: dict[str, np.ndarray]) -> None:
        self.blocks.append(data)

    def arms(self, mode: ArmMode, blend: float, start: int | None = None) -> None:
        """Switch the arms to ``mode`` from frame ``start`` (now) with a blend of ``blend`` seconds."""
        self.arm_schedule.append((self.frames if start is None else start, self.count(blend), mode))

    def channels(self) -> dict[str, np.ndarray]:
        return {name: np.concatenate([b[name] for b in self.blocks]) for name in CHANNELS}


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


def heel_off(data: dict[str, np.ndarray], t: np.ndarray, side: int, t_start: float, t_end: float,
             pitch: float) -> None:
    """Raise the heel of a planted foot over [t_start, t_end], pivoting about the planted toe joint."""
    index = max(int(np.count_nonzero(t < t_start)) - 1, 0)
    ankle, yaw = data["ankle"][index, side].copy(), float(data["foot_yaw"][index, side])
    toe = ankle + _toe_offset(side, yaw, 0.0)
    window = t >= t_start
    p = pitch * minjerk((t[window] - t_start) / max(t_end - t_start, 1e-6))
    data["ankle"][window, side] = toe - _toe_offset(side, np.full(len(p), yaw), p)
    data["foot_pitch"][window, side] = p


def _lift_profile(u: np.ndarray) -> np.ndarray:
    """Swing foot height over the swing, 0 to 1 to 0 with zero end velocities, highest early (u = 0.4):
    the foot clears the floor first, then travels forward and sets down."""
    u = np.clip(u, 0.0, 1.0)
    return u**2 * (1 - u) ** 3 / (0.4**2 * 0.6**3)


def _swing_foot(data: dict[str, np.ndarray], t: np.ndarray, side: int, t_lift: float, t_land: float,
                target: np.ndarray, target_yaw: float, clearance: float, heel: float = 0.0,
                heel_time: float = 0.25, relax: bool = True) -> None:
    """Move one planted foot to ``target``: the heel rises by ``heel`` (rad) over ``heel_time`` before
    lift-off (toe pivot), then the foot swings on a minimum-jerk arc ``clearance`` high and lands flat."""
    index = max(int(np.count_nonzero(t < t_lift)) - 1, 0)
    start = data["ankle"][index, side].copy()
    start_yaw = float(data["foot_yaw"][index, side])
    start_pitch = 0.0
    if heel > 0:
        heel_off(data, t, side, t_lift - heel_time, t_lift, heel)
        start = start + _toe_offset(side, start_yaw, 0.0) - _toe_offset(side, start_yaw, heel)
        start_pitch = heel
    target_yaw = start_yaw + wrap(target_yaw - start_yaw)
    u = (t - t_lift) / (t_land - t_lift)
    moving = u > 0
    w = minjerk(u[moving])
    pos = start + (target - start) * w[:, None]
    pos[:, 2] += clearance * _lift_profile(u[moving])
    data["ankle"][moving, side] = pos
    data["foot_yaw"][moving, side] = start_yaw + (target_yaw - start_yaw) * w
    data["foot_pitch"][moving, side] = start_pitch * (1 - minjerk(u[moving] / 0.5))
    # Mid swing the ankle relaxes (foot following the shin, toes slightly pointed), flat again to land.
    data["foot_relax"][moving, side] = np.sin(np.pi * np.clip(u[moving], 0, 1)) ** 2 if relax else 0.0
    data["foot_point"][moving, side] = np.deg2rad(5.0)


# --------------------------------------------------------------------------------------------
# Segments.
def stand(tl: Timeline, seconds: float, sway: float = 0.008, look: float = 0.0, breathe: bool = True) -> None:
    """Stand (or stay seated) with a slow weight shift, breathing and an optional look around."""
    n = tl.count(seconds)
    data, t = tl.block(n)
    envelope = minjerk(t / 0.6) * minjerk((t[-1] - t) / 0.6) if n > 2 else np.zeros(n)
    rng = tl.rng
    if sway:
        phase = rng.uniform(0, 2 * np.pi)
        period = rng.uniform(2.5, 4.5)
        lateral = sway * np.sin(2 * np.pi * t / period + phase) * envelope
        data["pelvis"][:, :2] += planar(data["heading"], np.stack((0 * t, lateral, 0 * t), -1))[:, :2]
    if breathe:
        data["spine_flex"] += np.deg2rad(1.0) * np.sin(2 * np.pi * t / rng.uniform(3.0, 4.5)) * envelope
    if look:
        data["neck_yaw"] += look * np.sin(2 * np.pi * t / rng.uniform(3.5, 6.0) + rng.uniform(0, 6)) * envelope
        data["neck_pitch"] += 0.3 * look * np.sin(2 * np.pi * t / rng.uniform(4.0, 7.0)) * envelope
    tl.append(data)


def _foot_on_path(path: Path, s: float, side: int, half_width: float) -> np.ndarray:
    xy = path.point(s) + SIDE[side] * half_width * path.left(s) - ANKLE_BACK * path.forward(s)
    return np.append(xy, ANKLE_SOLE[side])


def walk(tl: Timeline, path: Path, end: str = "close", support: int | None = None, lean: float | None = None,
         first: int | None = None) -> dict[str, float]:
    """Walk along ``path`` (starting at the current pelvis position and heading).

    end="close": the trailing foot closes beside the leading one and the pelvis stops at the
    path's end. end="support": the walk stops on the ``support`` foot's final footfall with the
    other foot planted a step behind (for a kick). Returns the step length and time used.
    """
    style = tl.style
    length = path.length
    n = max(int(round(length / style.step_length)), int(np.ceil(length / STEP_MAX)), 1)
    step = length / n
    period = style.step_time
    swing = style.swing_fraction * period
    double = period - swing
    pre = 0.3
    if end == "support":
        if support is None:
            raise ValueError("end='support' needs the support foot")
        first = support if n % 2 == 1 else 1 - support
    elif first is None:
        first = int(tl.rng.integers(2))
    lean = style.lean if lean is None else lean
    heading0 = float(tl.last("heading"))
    offset = 2 * np.pi * np.round((heading0 - path.heading(0.0)) / (2 * np.pi))

    falls = []  # (side, s, t_lift)
    for k in range(1, n + 1):
        side = first if k % 2 == 1 else 1 - first
        falls.append((side, k * step, pre + (k - 1) * period))
    if end == "close":
        falls.append((1 - falls[-1][0], length, pre + n * period))
    t_end = falls[-1][2] + swing + (0.45 if end == "close" else double)
    frames = tl.count(t_end)
    data, t = tl.block(frames)

    # Pelvis progress: midway between the feet in each double support, still at both ends.
    key_t, key_s = [0.0, pre], [0.0, 0.0]
    previous = 0.0
    for _side, s, t_lift in falls[:n]:
        key_t.append(t_lift + swing + 0.5 * double)
        key_s.append(0.5 * (s + previous))
        previous = s
    if end == "close":
        key_t.append(t_end)
        key_s.append(length)
    else:
        key_t.append(t_end)
        key_s.append(key_s[-1] + 0.5 * double * step / period)
    progress = keyframes(key_t, key_s, t)

    # Feet: each swing starts with a heel rise scaled by how far the foot trails the pelvis at lift-off.
    foot_s = [0.0, 0.0]
    for side, s, t_lift in falls:
        trailing = float(keyframes(key_t, key_s, np.array([t_lift]))[0]) - foot_s[side]
        heel = np.deg2rad(50.0) * float(np.clip((trailing - 0.05) / 0.3, 0.0, 1.0))
        target = _foot_on_path(path, s, side, style.half_width)
        _swing_foot(data, t, side, t_lift, t_lift + swing, target, float(path.heading(s) + offset), style.clearance,
                    heel=heel, heel_time=min(0.4, 0.75 * period))
        foot_s[side] = s
    if end == "support":
        trailing = key_s[-1] - foot_s[1 - support]
        heel = np.deg2rad(50.0) * float(np.clip((trailing - 0.05) / 0.3, 0.0, 1.0))
        heel_off(data, t, 1 - support, t_end - min(0.4, 0.75 * period), t_end, heel)

    # Lateral sway towards the stance foot, pelvic rotation and list, each step.
    sway_t, sway_v, yaw_t, yaw_v, roll_t, roll_v = [0.0, pre], [0.0, 0.0], [0.0, pre], [0.0, 0.0], [0.0], [0.0]
    for k, (side, _s, t_lift) in enumerate(falls[:n]):
        scale = 0.6 if k in (0, n - 1) else 1.0
        sway_t += [t_lift + 0.5 * swing, t_lift + swing + 0.5 * double]
        sway_v += [-SIDE[side] * style.sway * scale, 0.0]
        yaw_t.append(t_lift + swing)
        yaw_v.append(-SIDE[side] * style.pelvis_rotation * scale * step / 0.6)
        roll_t.append(t_lift + 0.5 * swing)
        roll_v.append(SIDE[side] * np.deg2rad(2.0) * scale)
    for keys_t, keys_v in ((sway_t, sway_v), (yaw_t, yaw_v), (roll_t, roll_v)):
        keys_t.append(t_end)
        keys_v.append(0.0)
    lateral = keyframes(sway_t, sway_v, t)
    data["pelvis"][:, :2] = path.point(progress) + lateral[:, None] * path.left(progress)
    data["heading"] = path.heading(progress) + offset
    speed = np.gradient(progress, 1.0 / tl.fps) / (step / period)
    envelope = np.clip(speed, 0.0, 1.0)
    data["yaw_osc"] = keyframes(yaw_t, yaw_v, t)
    data["roll"] = keyframes(roll_t, roll_v, t)
    data["pitch"] = data["pitch"] + lean * envelope
    data["spine_twist"] = -1.2 * data["yaw_osc"]
    data["spine_flex"] = data["spine_flex"] + np.deg2rad(2.0) * envelope
    if end == "close":
        # End exactly on the path's end pose.
        data["pelvis"][-1, :2] = path.point(length)
    tl.append(data)
    return {"step_length": step, "step_time": period, "steps": n}


def turn(tl: Timeline, heading: float | None = None, delta: float | None = None,
         step_angle: float = np.deg2rad(55.0)) -> None:
    """Stepping turn in place to ``heading`` (by the shorter way) or by the signed angle ``delta``: the foot
    on the turning side opens, the other follows, as many times as needed for steps of at most ``step_angle``."""
    style = tl.style
    heading0 = float(tl.last("heading"))
    if delta is None:
        delta = float(wrap(heading - heading0))
    if abs(delta) < 1e-3:
        return
    count = int(np.ceil(abs(delta) / step_angle))
    each = delta / count
    swing, double = 0.33, 0.08
    lead = 0 if delta > 0 else 1
    center = tl.last("pelvis")[:2]
    plan = []
    t0 = 0.15
    for i in range(count):
        new_heading = heading0 + (i + 1) * each
        feet = stance(center, new_heading, style.half_width)
        for j, side in enumerate((lead, 1 - lead)):
            t_lift = t0 + (2 * i + j) * (swing + double)
            plan.append((side, t_lift, feet[side], new_heading))
    t_end = plan[-1][1] + swing + 0.25
    data, t = tl.block(tl.count(t_end))
    sway_t, sway_v = [0.0], [0.0]
    for side, t_lift, target, new_heading in plan:
        _swing_foot(data, t, side, t_lift, t_lift + swing, target, new_heading, 0.07, relax=False)
        sway_t += [t_lift + 0.5 * swing, t_lift + swing + 0.5 * double]
        sway_v += [-SIDE[side] * 0.012, 0.0]
    sway_t.append(t_end)
    sway_v.append(0.0)
    data["heading"] = heading0 + data["foot_yaw"].mean(axis=1) - tl.last("foot_yaw").mean()
    lateral = keyframes(sway_t, sway_v, t)
    data["pelvis"][:, :2] = center + planar(data["heading"], np.stack((0 * t, lateral, 0 * t), -1))[:, :2]
    tl.append(data)


def kick(tl: Timeline, ball: np.ndarray, radius: float, direction: float, foot: int) -> None:
    """Kick from the walk's last footfall (support foot planted beside the ball, kicking foot behind):
    back swing, the foot accelerates through the back of the ball, follows through, and comes back down
    beside the support foot, a little behind the ball's spot."""
    style = tl.style
    support = 1 - foot
    fwd = np.array([np.cos(direction), np.sin(direction), 0.0])
    ball3 = np.array([ball[0], ball[1], radius])
    start = tl.last("ankle")
    support_pos = start[support]
    toe_pitch = np.deg2rad(30.0)
    toe_offset = (rot_z(direction) @ Y_UP_TO_Z_UP @ rot_x(toe_pitch)) @ _REST[TOE[foot]]
    toe_contact = ball3 - fwd * (radius + 0.01)
    toe_contact[2] = max(0.065, 0.6 * radius)
    ball_floor = ball3 * np.array([1, 1, 0])
    along_support = float((support_pos - ball_floor) @ fwd)
    back_swing = ball_floor + fwd * (along_support - 0.32) + np.array([0, 0, 0.26])
    follow = ball_floor + fwd * 0.32 + np.array([0, 0, 0.30])
    land = support_pos + planar(direction, np.array([-0.18, -SIDE[support] * 2 * style.half_width, 0.0]))
    land[2] = ANKLE_SOLE[foot]
    key_t = np.array([0.0, 0.30, 0.50, 0.64, 1.15])
    keys = np.stack((start[foot], back_swing, toe_contact - toe_offset, follow, land))
    pitches = np.array([float(tl.last("foot_pitch")[foot]), np.deg2rad(25.0), toe_pitch, np.deg2rad(15.0), 0.0])
    t_end = 1.6
    data, t = tl.block(tl.count(t_end))
    spline = CubicSpline(key_t, keys, bc_type="clamped")
    pitch_spline = CubicSpline(key_t, pitches, bc_type="clamped")
    active = t <= key_t[-1]
    data["ankle"][active, foot] = spline(t[active])
    data["foot_pitch"][active, foot] = pitch_spline(t[active])
    data["ankle"][~active, foot] = land
    data["foot_pitch"][~active, foot] = 0.0
    # The ankle relaxes through the swing (toes pointed), the foot flat again to land.
    data["foot_relax"][:, foot] = minjerk(t / 0.25) * (1 - minjerk((t - 0.75) / 0.35))
    data["foot_point"][:, foot] = np.deg2rad(25.0)
    start_yaw = float(tl.last("foot_yaw")[foot])
    data["foot_yaw"][:, foot] = start_yaw + wrap(direction - start_yaw) * minjerk(t / 0.4)
    tl.events["kick_contact"] = tl.frames - 1 + int(round(0.50 * tl.fps))

    # Pelvis: over the support foot through the kick, leaning back a little, then centred again.
    pelvis0 = tl.last("pelvis")
    over_support = support_pos[:2] + planar(direction, np.array([ANKLE_BACK - 0.04, -SIDE[support] * 0.03, 0]))[:2]
    final_center = 0.5 * (support_pos[:2] + land[:2]) + fwd[:2] * ANKLE_BACK
    key_pt = [0.0, 0.3, 0.55, 1.15, t_end]
    xy = np.stack((pelvis0[:2], over_support, over_support + 0.05 * fwd[:2], final_center, final_center))
    z = [pelvis0[2], style.stand_height - 0.03, style.stand_height - 0.04, style.stand_height, style.stand_height]
    data["pelvis"] = np.concatenate((keyframes(key_pt, xy, t), keyframes(key_pt, z, t)[:, None]), axis=1)
    heading0 = float(tl.last("heading"))
    target_heading = heading0 + wrap(direction - heading0)
    data["heading"] = heading0 + (target_heading - heading0) * minjerk(t / 0.5)
    spin = SIDE[foot] * np.deg2rad(-8.0)
    data["yaw_osc"] = keyframes([0.0, 0.3, 0.55, 1.15], [float(tl.last("yaw_osc")), -spin, spin, 0.0], t)
    data["pitch"] = keyframes([0.0, 0.5, 1.2], [float(tl.last("pitch")), np.deg2rad(-6.0), 0.0], t)
    data["roll"] = keyframes([0.0, 0.5, 1.2], [float(tl.last("roll")), SIDE[support] * np.deg2rad(3.0), 0.0], t)
    data["spine_twist"] = -1.0 * data["yaw_osc"]
    data["spine_flex"] = keyframes([0.0, 0.5, 1.2], [float(tl.last("spine_flex")), np.deg2rad(4.0), 0.0], t)
    tl.append(data)


def sit_down(tl: Timeline, seat_xy: np.ndarray, pelvis_height: float, seconds: float) -> None:
    """Lower the pelvis backwards onto the seat (hips and knees flexing to about 90 degrees), the trunk
    leaning forward on the way down and upright again once seated. Starts standing, facing away."""
    n = tl.count(seconds)
    data, t = tl.block(n)
    p0 = tl.last("pelvis")
    u = [0.0, 0.3, 0.65, 1.0]
    times = [seconds * x for x in u]
    back = np.array([0.0, 0.15, 0.75, 1.0])
    down = np.array([0.0, 0.12, 0.85, 1.0])
    xy = p0[:2] + back[:, None] * (np.asarray(seat_xy) - p0[:2])
    z = p0[2] + down * (pelvis_height - p0[2])
    data["pelvis"] = np.concatenate((keyframes(times, xy, t), keyframes(times, z, t)[:, None]), axis=1)
    data["pitch"] = keyframes(times, np.deg2rad([0.0, 22.0, 30.0, 4.0]) + tl.last("pitch") * np.array([1, 0, 0, 0]), t)
    data["spine_flex"] = keyframes(times, np.deg2rad([0.0, 12.0, 18.0, 6.0]) + tl.last("spine_flex") * np.array(
        [1, 0, 0, 0]), t)
    tl.events["seated"] = tl.frames - 1 + n
    tl.append(data)


def bend_pose(center: np.ndarray, heading: float, depth: float, stand_height: float) -> dict[str, np.ndarray]:
    """Channel values of a forward bend of ``depth`` in [0, 1] (0 standing, 1 deepest) at a standing spot."""
    depth = np.asarray(depth, dtype=float)
    fwd = np.array([np.cos(heading), np.sin(heading)])
    xy = np.asarray(center, dtype=float)[:2] - np.multiply.outer(0.2 * depth, fwd)
    z = stand_height - 0.42 * depth
    return {"pelvis": np.concatenate((xy, z[..., None]), axis=-1), "pitch": np.deg2rad(38.0) * depth,
            "spine_flex": np.deg2rad(46.0) * depth, "neck_pitch": np.deg2rad(12.0) * depth}


def _blend_to(tl: Timeline, seconds: float, values: dict[str, np.ndarray]) -> None:
    """Minimum-jerk blend of the given channels from their current values to ``values``."""
    n = tl.count(seconds)
    data, t = tl.block(n)
    w = minjerk(t / seconds)
    for name, value in values.items():
        start = tl.last(name)
        data[name] = start + np.multiply.outer(w, np.asarray(value) - start)
    tl.append(data)


# --------------------------------------------------------------------------------------------
# Arms.
def _arm_rel_to_world(ctx: ArmContext, rel: np.ndarray, pole_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    heading = ctx.channels["heading"][:, None]
    return ctx.shoulder + planar(heading, rel), planar(heading, pole_rel)


def natural_arms(style: BodyStyle) -> ArmMode:
    """Arms hanging relaxed, elbows a little bent, swinging against the legs."""

    def mode(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
        rel = np.zeros((len(ctx.t), 2, 3))
        poles = np.zeros_like(rel)
        for side in range(2):
            swing = -SIDE[side] * style.arm_swing * ctx.swing  # the arm opposite the forward leg comes forward
            reach = ARM_LENGTH[side] * (0.97 - 0.07 * np.clip(swing / max(style.arm_swing, 1e-6), 0, 1))
            lateral = SIDE[side] * 0.05
            fwd = 0.03 + swing
            rel[:, side] = np.stack((fwd, np.full_like(fwd, lateral),
                                     -np.sqrt(np.maximum(reach**2 - fwd**2 - lateral**2, 1e-4))), -1)
            poles[:, side] = (-1.0, SIDE[side] * 0.3, 0.0)
        return _arm_rel_to_world(ctx, rel, poles)

    return mode


def sitting_arms(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
    """Hands resting on the thighs."""
    rel = np.array([[0.30, 0.02, -0.38], [0.30, -0.02, -0.38]])
    poles = np.array([[-1.0, 0.6, -0.2], [-1.0, -0.6, -0.2]])
    return _arm_rel_to_world(ctx, np.broadcast_to(rel, ctx.shoulder.shape), np.broadcast_to(poles, ctx.shoulder.shape))


def box_arms(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
    """Wrists on the box's side faces, elbows out and down."""
    targets = ctx.box_center[:, None] + planar(ctx.box_heading[:, None], np.broadcast_to(ctx.grasp_local,
                                                                                       ctx.shoulder.shape))
    poles = planar(ctx.channels["heading"][:, None], np.array([[-0.7, 0.5, -1.0], [-0.7, -0.5, -1.0]]))
    return targets, poles


def raise_arms(sides: tuple[int, ...], style: str, t_start: float, rise: float, hold: float, lower: float,
               base: ArmMode) -> ArmMode:
    """Raise the arms of ``sides`` forward, sideways or overhead, hold, lower; other arms as ``base``."""
    top = {"forward": np.deg2rad(95.0), "sideways": np.deg2rad(90.0), "overhead": np.deg2rad(165.0)}[style]

    def mode(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
        targets, poles = base(ctx)
        tau = ctx.t - t_start
        alpha = np.deg2rad(12.0) + (top - np.deg2rad(12.0)) * (minjerk(tau / rise) - minjerk((tau - rise - hold) / lower))
        rel_t = np.zeros((len(ctx.t), 2, 3))
        rel_p = np.zeros_like(rel_t)
        for side in sides:
            s = SIDE[side]
            if style == "forward":
                plane, pole = np.array([1.0, 0.12 * s]), np.array([-0.3, s * 1.0, 0.0])
            elif style == "sideways":
                plane, pole = np.array([0.1, s * 1.0]), np.array([-1.0, 0.0, -0.1])
            else:
                plane, pole = np.array([0.45, s * 0.89]), np.array([-0.89, s * 0.45, 0.0])
            plane = plane / np.linalg.norm(plane)
            direction = np.stack((np.sin(alpha) * plane[0], np.sin(alpha) * plane[1], -np.cos(alpha)), -1)
            rel_t[:, side] = 0.96 * ARM_LENGTH[side] * direction
            rel_p[:, side] = pole
        world_t, world_p = _arm_rel_to_world(ctx, rel_t, rel_p)
        for side in sides:
            targets[:, side], poles[:, side] = world_t[:, side], world_p[:, side]
        return targets, poles

    return mode


def wave_arm(side: int, t_start: float, rise: float, waving: float, lower: float, frequency: float,
             base: ArmMode) -> ArmMode:
    """Raise the upper arm out to the side with the forearm up beside the head, swing the forearm side to
    side at ``frequency`` Hz, lower the arm; the other arm as ``base``."""
    s = SIDE[side]
    lengths = (np.linalg.norm(_REST[ELBOW[side]]), np.linalg.norm(_REST[WRIST[side]]))

    def direction(angle: np.ndarray) -> np.ndarray:  # from straight down towards the side, a little forward
        return unit(np.stack((0.15 + 0 * angle, s * np.sin(angle), -np.cos(angle)), -1))

    def mode(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
        targets, poles = base(ctx)
        tau = ctx.t - t_start
        up = minjerk(tau / rise) - minjerk((tau - rise - waving) / lower)
        envelope = minjerk((tau - 0.8 * rise) / 0.3) * minjerk((rise + waving - tau) / 0.3)
        swing = np.deg2rad(25.0) * np.sin(2 * np.pi * frequency * (tau - 0.8 * rise)) * envelope
        upper = np.deg2rad(15.0) + np.deg2rad(65.0) * up  # upper arm elevation from hanging
        bend = np.deg2rad(20.0) + np.deg2rad(80.0) * up + swing  # forearm relative to the upper arm
        rel = lengths[0] * direction(upper) + lengths[1] * direction(upper + bend)
        hinge = np.broadcast_to(np.array([s, 0.0, 0.0]), rel.shape)  # bend in the frontal plane
        pole = np.cross(rel, hinge)  # makes the IK's hinge (pole x target) this axis
        heading = ctx.channels["heading"]
        targets[:, side] = ctx.shoulder[:, side] + planar(heading, rel)
        poles[:, side] = planar(heading, pole)
        return targets, poles

    return mode


# --------------------------------------------------------------------------------------------
# Solving the body.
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


# --------------------------------------------------------------------------------------------
# Tasks.
@dataclass
class ProceduralMotion:
    """A generated motion with what the tests and the dataset builder need to know about it."""

    motion: SMPLMotion
    events: dict[str, int]  # named frames: kick_contact, seated, grasp, lift, put_down, release
    box_center: np.ndarray | None = None  # (T, 3) the carried box's centre, carry_box only
    box_yaw: np.ndarray | None = None  # (T,)
    kick_foot: str = ""
    ankle_error: float = 0.0
    wrist_error: float = 0.0
    info: dict = field(default_factory=dict)


def _go_to(tl: Timeline, goal: np.ndarray, goal_heading: float | None = None, end: str = "close",
           support: int | None = None, lean: float | None = None, turn_limit: float = np.deg2rad(40.0)) -> None:
    """Turn in place first when the goal lies far off the current heading, then walk there."""
    here = tl.last("pelvis")[:2]
    chord = np.asarray(goal, dtype=float) - here
    if np.linalg.norm(chord) < 0.05:
        if goal_heading is not None:
            turn(tl, goal_heading)
        return
    bearing = float(np.arctan2(chord[1], chord[0]))
    if abs(wrap(bearing - tl.last("heading"))) > turn_limit:
        turn(tl, bearing)
    path = plan_path(here, float(tl.last("heading")), goal, goal_heading)
    walk(tl, path, end=end, support=support, lean=lean)


def _navigate(tl: Timeline, scene: Scene) -> None:
    goal = scene.target_xy
    heading = None
    if scene.object_pose is not None:
        to_object = scene.object_pose.xy - goal
        heading = float(np.arctan2(to_object[1], to_object[0]))
    _go_to(tl, goal, heading)


def _avoid(tl: Timeline, scene: Scene) -> None:
    here = tl.last("pelvis")[:2]
    goal = scene.target_xy
    obstacle = scene.object_pose.xy
    line = goal - here
    cross = line[0] * (obstacle - here)[1] - line[1] * (obstacle - here)[0]
    side = -np.sign(cross) if abs(cross) > 0.05 * np.linalg.norm(line) else (1.0 if tl.rng.random() < 0.5 else -1.0)
    clearance = float(tl.rng.uniform(0.4, 0.55))
    path = plan_detour(here, float(tl.last("heading")), goal, obstacle, scene.object_radius, clearance, side)
    walk(tl, path)
    tl.events["passed"] = tl.frames - 1


def _kick(tl: Timeline, scene: Scene) -> None:
    ball = scene.object_pose.xy
    radius = scene.object_radius
    foot = 0 if scene.side == "left" else 1
    support = 1 - foot
    here = tl.last("pelvis")[:2]
    to_ball = ball - here
    direction = float(np.arctan2(to_ball[1], to_ball[0]))
    fwd = np.array([np.cos(direction), np.sin(direction)])
    left = np.array([-fwd[1], fwd[0]])
    width = tl.style.half_width
    # The walk's last footfall puts the support foot beside and a little behind the ball, the kicking
    # foot's footfalls on the ball's line.
    end = ball + SIDE[support] * width * left + fwd * (ANKLE_BACK - 0.08)
    if abs(wrap(direction - tl.last("heading"))) > np.deg2rad(70.0):
        turn(tl, direction)
    path = plan_path(here, float(tl.last("heading")), end, direction)
    walk(tl, path, end="support", support=support)
    kick(tl, ball, radius, direction, foot)


def _sit(tl: Timeline, scene: Scene) -> None:
    seat = scene.object_pose
    facing = seat.yaw
    fwd = seat.forward
    feet_ahead = float(tl.rng.uniform(0.40, 0.46))
    pelvis_seat = scene.target_xy
    standing = pelvis_seat + fwd * (feet_ahead + ANKLE_BACK)
    _go_to(tl, standing, facing + np.pi)
    stand(tl, tl.rng.uniform(0.15, 0.3), sway=0.0)
    delta = float(wrap(facing - tl.last("heading")))
    if tl.rng.random() < 0.5:  # about face either way round
        delta -= 2 * np.pi * np.sign(delta)
    turn(tl, delta=delta)
    seconds = float(tl.rng.uniform(1.6, 2.1))
    tl.arms(sitting_arms, seconds)
    sit_down(tl, pelvis_seat, scene.seated_pelvis_height, seconds)


def _grasp_geometry(scene: Scene, approach: float) -> tuple[float, float, float, np.ndarray]:
    """Box half extents (along the approach, across it), height, and grasp points in the heading frame."""
    depth, width, height = scene.object_size
    quarter = int(np.round(wrap(approach - scene.object_pose.yaw) / (np.pi / 2))) % 2
    along, across = (0.5 * depth, 0.5 * width) if quarter == 0 else (0.5 * width, 0.5 * depth)
    # Palms on the side faces, fingers down: the wrist joints a little below the top edges.
    top = 0.5 * height - 0.03
    grasp = np.array([[-0.3 * along, across + 0.035, top], [-0.3 * along, -(across + 0.035), top]])
    return along, across, height, grasp


def _bend_depth(tl: Timeline, center: np.ndarray, heading: float, grasp_world: np.ndarray) -> float:
    """Shallowest bend at which both wrists reach their grasp points with the arms not fully straight."""
    depths = np.linspace(0.2, 1.0, 33)
    pose = bend_pose(center, heading, depths, tl.style.stand_height)
    n = len(depths)
    ch = {name: np.zeros((n,) + shape) for name, shape in CHANNELS.items()}
    ch["heading"][:] = heading
    ch.update(pose)
    _, _, pos = torso_forward_kinematics(ch)
    dist = np.linalg.norm(pos[:, list(SHOULDER)] - grasp_world[None], axis=-1)
    ok = np.all(dist <= ARM_REACH * ARM_LENGTH, axis=1)
    return float(depths[np.argmax(ok)]) if np.any(ok) else 1.0


def _carry(tl: Timeline, scene: Scene) -> None:
    rng = tl.rng
    box = scene.object_pose
    here = tl.last("pelvis")[:2]
    # Approach along the normal of the box face turned most towards the person.
    to_person = np.arctan2(*(here - box.xy)[::-1])
    quarter = np.round(wrap(to_person - box.yaw) / (np.pi / 2))
    approach = float(wrap(box.yaw + quarter * np.pi / 2 + np.pi))
    along, across, height, grasp = _grasp_geometry(scene, approach)
    gap = 0.14
    fwd = np.array([np.cos(approach), np.sin(approach)])
    standing = box.xy - fwd * (along + gap)
    tl.box_grasp = grasp
    tl.box_yaw_offset = float(wrap(box.yaw - approach))
    tl.box_carry = np.array([0.13 + along, 0.0, -0.03])
    box_floor = np.array([box.x, box.y, 0.5 * height])

    _go_to(tl, standing, approach)
    grasp_world = box_floor + planar(approach, grasp)
    depth = _bend_depth(tl, standing, approach, grasp_world)
    bend = bend_pose(standing, approach, depth, tl.style.stand_height)
    down, up = float(rng.uniform(0.9, 1.2)), float(rng.uniform(0.9, 1.2))

    reach_start = tl.frames - 1 + tl.count(0.25 * down)
    tl.arms(box_arms, 0.75 * down, start=reach_start)
    _blend_to(tl, down, bend)
    tl.events["grasp"] = tl.frames - 1
    stand(tl, 0.2, sway=0.0, breathe=False)
    lift = tl.frames - 1
    tl.events["lift"] = lift
    tl.box.append(BoxPhase("rest", 0, lift, box_floor, approach))
    carry_lean = np.deg2rad(-3.0)
    _blend_to(tl, up, {"pelvis": np.append(standing, tl.style.stand_height), "pitch": carry_lean,
                       "spine_flex": 0.0, "neck_pitch": 0.0})
    tl.box.append(BoxPhase("lift", lift, tl.frames - 1, box_floor, approach))
    carry_start = tl.frames - 1

    # Walk to the drop-off, facing the marker.
    target = scene.target_xy
    here = tl.last("pelvis")[:2]
    to_target = target - here
    drop_heading = float(np.arctan2(to_target[1], to_target[0]))
    drop_standing = target - np.array([np.cos(drop_heading), np.sin(drop_heading)]) * (along + gap)
    _go_to(tl, drop_standing, drop_heading, lean=0.0, turn_limit=np.deg2rad(45.0))
    stand(tl, 0.2, sway=0.0, breathe=False)
    drop_heading = float(tl.last("heading"))
    drop_floor = np.array([target[0], target[1], 0.5 * height])
    put = tl.frames - 1
    tl.box.append(BoxPhase("carry", carry_start, put))
    bend = bend_pose(drop_standing, drop_heading, depth, tl.style.stand_height)
    _blend_to(tl, float(rng.uniform(0.9, 1.2)), bend)
    tl.events["put_down"] = tl.frames - 1
    tl.box.append(BoxPhase("put", put, tl.frames - 1, drop_floor, drop_heading))
    stand(tl, 0.2, sway=0.0, breathe=False)
    release = tl.frames - 1
    tl.events["release"] = release
    tl.box.append(BoxPhase("rest", tl.events["put_down"], 10**9, drop_floor, drop_heading))
    rise = float(rng.uniform(0.9, 1.2))
    tl.arms(natural_arms(tl.style), 0.8 * rise)
    _blend_to(tl, rise, {"pelvis": np.append(drop_standing, tl.style.stand_height), "pitch": 0.0,
                         "spine_flex": 0.0, "neck_pitch": 0.0})


def _idle(tl: Timeline, scene: Scene) -> None:
    stand(tl, tl.rng.uniform(5.0, 8.0), sway=float(tl.rng.uniform(0.008, 0.02)),
          look=float(np.deg2rad(tl.rng.uniform(10, 25))))


def _arm_raise(tl: Timeline, scene: Scene) -> None:
    rng = tl.rng
    sides = (0, 1) if scene.side == "both" else ((0,) if scene.side == "left" else (1,))
    rise, hold, lower = float(rng.uniform(1.0, 1.4)), float(rng.uniform(1.0, 2.0)), float(rng.uniform(1.0, 1.4))
    t_start = tl.duration + 1.0 / tl.fps
    mode = raise_arms(sides, scene.style, t_start, rise, hold, lower, natural_arms(tl.style))
    tl.arms(mode, 0.3)
    stand(tl, rise + hold + lower, sway=0.006)
    tl.arms(natural_arms(tl.style), 0.3)


def _wave(tl: Timeline, scene: Scene) -> None:
    rng = tl.rng
    side = 0 if scene.side == "left" else 1
    rise, waving, lower = float(rng.uniform(0.8, 1.1)), float(rng.uniform(2.0, 3.0)), float(rng.uniform(0.8, 1.1))
    t_start = tl.duration + 1.0 / tl.fps
    mode = wave_arm(side, t_start, rise, waving, lower, float(rng.uniform(1.5, 2.2)), natural_arms(tl.style))
    tl.arms(mode, 0.3)
    stand(tl, rise + waving + lower, sway=0.006)
    tl.arms(natural_arms(tl.style), 0.3)


def _turn_in_place(tl: Timeline, scene: Scene) -> None:
    turn(tl, delta=scene.turn_angle)


TASK_BUILDERS: dict[str, Callable[[Timeline, Scene], None]] = {
    "navigate": _navigate, "avoid_obstacle": _avoid, "kick_ball": _kick, "sit": _sit, "carry_box": _carry,
    "idle": _idle, "arm_raise": _arm_raise, "wave": _wave, "turn_in_place": _turn_in_place,
}


def generate_with_info(scene: Scene, rng: np.random.Generator, fps: float = FPS) -> ProceduralMotion:
    """The motion for ``scene`` with its event frames, box trajectory and IK residuals."""
    for _attempt in range(5):  # a rare slow draw of the style on a large layout is drawn again
        style = BodyStyle.sample(rng)
        tl = Timeline(fps, style, scene.start, rng)
        stand(tl, rng.uniform(0.4, 1.0))
        TASK_BUILDERS[scene.task](tl, scene)
        if tl.duration <= MAX_DURATION - 0.3:
            break
    else:
        raise ValueError(f"the {scene.task} layout needs {tl.duration:.1f} s, more than {MAX_DURATION} s; "
                         "sample a smaller layout")
    remaining = MIN_DURATION - tl.duration
    tail = max(float(rng.uniform(0.6, 1.4)), remaining + float(rng.uniform(0.1, 0.5)))
    tail = min(tail, MAX_DURATION - tl.duration - 1.0 / fps)
    if tail > 0.1:
        seated = scene.task == "sit"
        stand(tl, tail, sway=0.0 if seated else 0.006)
    body = solve_body(tl)
    text = instruction(scene, rng)
    motion = SMPLMotion(fps=fps, pose=body.pose, trans=body.trans, text=text, up_axis="z",
                        name=f"procedural_{scene.task}", source="procedural", texts=paraphrases(scene))
    kick_foot = scene.side if scene.task == "kick_ball" else ""
    return ProceduralMotion(motion, dict(tl.events), body.box_center, body.box_yaw, kick_foot, body.ankle_error,
                            body.wrist_error, {"style": style})


def generate(scene: Scene, rng: np.random.Generator, fps: float = FPS) -> SMPLMotion:
    """A procedural SMPL motion (Z-up, ``fps``) performing ``scene``'s task, with a templated instruction."""
    return generate_with_info(scene, rng, fps).motion
