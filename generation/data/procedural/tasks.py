"""Per-task builders on a :class:`Timeline` and the entry points :func:`generate_with_info` and
:func:`generate`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from generation.data.instructions import instruction, paraphrases
from generation.data.paths import plan_detour, plan_path, planar, wrap
from generation.data.procedural.arms import box_arms, natural_arms, raise_arms, sitting_arms, wave_arm
from generation.data.procedural.body import (
    ANKLE_BACK,
    ARM_LENGTH,
    ARM_REACH,
    FPS,
    MAX_DURATION,
    MIN_DURATION,
    SHOULDER,
    SIDE,
    BodyStyle,
)
from generation.data.procedural.gait import _blend_to, bend_pose, kick, sit_down, stand, turn, walk
from generation.data.procedural.solve import solve_body, torso_forward_kinematics
from generation.data.procedural.timeline import CHANNELS, BoxPhase, Timeline
from generation.data.scene import Scene
from generation.smpl.motion import SMPLMotion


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
