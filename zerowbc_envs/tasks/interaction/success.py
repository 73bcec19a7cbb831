"""Task success of the paper's interaction tasks, judged on recorded trajectories.

A trial succeeds only if the task completes without a fall or an unsafe collision (the paper's
protocol; "intervention" has no simulated counterpart). Two judges share the task criteria:

- :func:`judge_physical`: the simulated robot and props (:class:`BodyTrack` of the robot,
  :class:`PropTrack` of the physics), as the benchmark's tracked columns;
- :func:`judge_kinematic`: the reference motion alone, before physics (does the reference itself
  sit on the sofa, reach the chair, swing its foot through the ball, carry its hands from the box
  to the target?).

Every threshold is a field of :class:`Thresholds`, with the reason for its value. The criteria:

- obstacle avoidance: the pelvis reaches the goal region (``goal_radius`` around the goal) and
  the robot never touches the obstacle (kinematically: no tracked point enters its footprint grown
  by the point's body radius);
- ball kicking: the ball travels at least ``ball_distance`` within ``ball_angle`` of the intended
  direction (kinematically: a foot passes the ball at ``kick_speed`` or faster, moving within
  ``ball_angle`` of that direction);
- sofa and chair sitting: for at least ``sit_duration`` without a break, the pelvis is over the
  seat surface and the seat carries at least ``seat_support_fraction`` of the robot's weight
  through the seat bodies (kinematically: the pelvis is over the seat at a seated height);
- box moving: the box is lifted ``box_lift`` off the floor and ends at rest on the floor within
  ``box_target`` of the target (kinematically: the hands reach the box, rise, and come down with
  the box's carried position within ``box_target`` of the target);
- chair navigation: the robot ends still (``stop_speed``), its pelvis within ``nav_distance`` of
  the chair's footprint circle (the dataset's "stop in front of it" distance is measured from the
  same circle), facing it within ``facing_angle``.

Frames: world, Z-up, metres; the floor is z = 0. Arrays are time-first ``(T, ...)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from zerowbc_envs.scene.props import CHAIR_BACKREST_DEPTH, SOFA_ARM_WIDTH, SOFA_BACKREST_DEPTH, PropSpec

TASK_PROPS: dict[str, str] = {
    "obstacle_avoidance": "obstacle", "ball_kicking": "ball", "sofa_sitting": "sofa", "box_moving": "box",
    "chair_navigation": "chair", "chair_sitting": "chair",
}
TASK_IDS: tuple[str, ...] = tuple(TASK_PROPS)
SITTING_TASKS = ("sofa_sitting", "chair_sitting")


@dataclass(frozen=True)
class Thresholds:
    """The numbers every judgement uses (SI units, angles in radians)."""

    goal_radius: float = 0.5  # m, the goal region around an obstacle course's goal
    ball_distance: float = 1.0  # m (the criterion)
    ball_angle: float = math.radians(45.0)  # from the intended direction (the criterion)
    kick_speed: float = 1.0  # m/s, the kinematic foot speed at the ball (a kick, not a touch)
    foot_reach: float = 0.12  # m, ankle to toe: how far beyond the ankle the foot meets the ball
    sit_duration: float = 2.0  # s (the criterion)
    seat_support_fraction: float = 0.25  # of the robot's weight through the seat bodies
    seat_margin: float = 0.05  # m, the seat rectangle grows by this (the pelvis may hang over the edge)
    seated_height: tuple[float, float] = (0.0, 0.30)  # m, pelvis above the seat surface (kinematic)
    box_lift: float = 0.05  # m, lowest point of the box above the floor
    box_target: float = 0.3  # m (the criterion)
    box_rest_height: float = 0.02  # m, the box's lowest point at the end (resting on the floor)
    box_rest_speed: float = 0.1  # m/s
    box_reach: float = 0.35  # m, hands' midpoint to the box centre when it is grasped (kinematic)
    nav_distance: float = 0.5  # m (the criterion)
    facing_angle: float = math.radians(45.0)  # heading to the chair's centre: the chair is in front
    stop_speed: float = 0.2  # m/s, mean pelvis speed over the last ``stop_window`` s
    stop_window: float = 0.5  # s
    fall_pelvis_height: float = 0.35  # m: below a seated pelvis (about 0.5 m on a 0.42 m seat)
    fall_tilt: float = math.radians(70.0)  # torso axis from vertical: beyond any bend of the tasks
    # N, robot-prop contact force at any control step: about twice the G1's weight (33.3 kg, 327 N).
    # A seated robot puts about one weight on its seat; twice that is an impact, not a rest.
    unsafe_force: float = 650.0
    touch_force: float = 1.0  # N: contact with an obstacle counts as touching it
    body_radius: dict[str, float] = field(default_factory=lambda: {"pelvis": 0.15, "wrists": 0.05, "feet": 0.06})

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            values = value.values() if isinstance(value, dict) else np.atleast_1d(value)
            if not all(math.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"Thresholds.{name} must be finite and >= 0, got {value}")
        if not self.seated_height[0] < self.seated_height[1]:
            raise ValueError(f"Thresholds.seated_height must be (low, high), got {self.seated_height}")


@dataclass(frozen=True)
class TaskGoal:
    """What a trial of ``task`` must achieve: its prop, and the goal point where the task has one.

    ``goal_xy``: the obstacle course's goal, or the box's drop-off target (other tasks: None).
    ``direction``: the ball's intended direction (unit xy); None: from the robot's start to the ball.
    ``start_xy``: where the robot starts.
    """

    task: str
    prop: PropSpec
    goal_xy: tuple[float, float] | None = None
    direction: tuple[float, float] | None = None
    start_xy: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.task not in TASK_PROPS:
            raise ValueError(f"unknown task {self.task!r}; expected one of {TASK_IDS}")
        if self.prop.kind != TASK_PROPS[self.task]:
            raise ValueError(f"task {self.task!r} needs a {TASK_PROPS[self.task]} prop, got a {self.prop.kind}")
        if self.task in ("obstacle_avoidance", "box_moving") and self.goal_xy is None:
            raise ValueError(f"task {self.task!r} needs goal_xy")

    @property
    def kick_direction(self) -> np.ndarray:
        d = np.asarray(self.direction if self.direction is not None
                       else np.array([self.prop.x, self.prop.y]) - np.asarray(self.start_xy), dtype=float)
        norm = np.linalg.norm(d)
        if not norm > 0:
            raise ValueError("the ball's intended direction is undefined (the ball stands at the start)")
        return d / norm


@dataclass
class BodyTrack:
    """A robot's (or a reference's) trajectory at the control rate.

    time (T,) s; pelvis (T, 3); heading (T,) yaw of the pelvis; tilt (T,) angle of the torso's
    axis from vertical (rad); wrists (T, 2, 3) and feet (T, 2, 3), left then right (ankle bodies).
    """

    time: np.ndarray
    pelvis: np.ndarray
    heading: np.ndarray
    tilt: np.ndarray
    wrists: np.ndarray
    feet: np.ndarray

    def __post_init__(self) -> None:
        t = len(self.time)
        shapes = {"pelvis": (t, 3), "heading": (t,), "tilt": (t,), "wrists": (t, 2, 3), "feet": (t, 2, 3)}
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ValueError(f"BodyTrack.{name} must have shape {shape}, got {value.shape}")
            setattr(self, name, value)
        self.time = np.asarray(self.time, dtype=float)
        if t < 2 or np.any(np.diff(self.time) <= 0):
            raise ValueError("BodyTrack.time must hold at least two increasing times")

    @property
    def dt(self) -> np.ndarray:
        return np.diff(self.time)


@dataclass
class PropTrack:
    """What the physics says about the props over a trial, at the same times as the robot's track.

    position (T, 3): the task prop's body position (free props: their centre; static ones: floor point);
    support_force (T,): vertical force the task prop exerts on the robot's seat bodies (N);
    target_force (T,): total contact force between the robot and the task prop (N);
    max_force (T,): the largest contact force between the robot and any one prop (N);
    robot_weight: N.
    """

    position: np.ndarray
    support_force: np.ndarray
    target_force: np.ndarray
    max_force: np.ndarray
    robot_weight: float

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, dtype=float)
        for name in ("support_force", "target_force", "max_force"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        if self.position.ndim != 2 or self.position.shape[1] != 3:
            raise ValueError(f"PropTrack.position must be (T, 3), got {self.position.shape}")
        if not self.robot_weight > 0:
            raise ValueError(f"PropTrack.robot_weight must be > 0, got {self.robot_weight}")


@dataclass(frozen=True)
class Verdict:
    """A judgement: success, the reason in words, and the numbers behind it."""

    success: bool
    reason: str
    details: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"success": self.success, "reason": self.reason, "details": dict(self.details)}


# ---------------------------------------------------------------- geometry
def to_prop_frame(prop: PropSpec, xy: np.ndarray) -> np.ndarray:
    """Points (..., 2) in the prop's planar frame (+x its front)."""
    d = np.asarray(xy, dtype=float) - np.array([prop.x, prop.y])
    c, s = math.cos(prop.yaw), math.sin(prop.yaw)
    return np.stack((c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]), axis=-1)


def seat_rectangle(prop: PropSpec) -> tuple[np.ndarray, np.ndarray]:
    """The seat surface as (centre, half extents) in the prop frame (between the backrest and the front
    edge, and between a sofa's arms), as :mod:`zerowbc_envs.scene.props` builds it."""
    depth, width, _ = prop.size
    if prop.kind == "sofa":
        back = min(SOFA_BACKREST_DEPTH, 0.5 * depth)
        half_width = 0.5 * width - min(SOFA_ARM_WIDTH, 0.2 * width)
    elif prop.kind == "chair":
        back, half_width = CHAIR_BACKREST_DEPTH, 0.5 * width
    else:
        raise ValueError(f"a {prop.kind} has no seat")
    return np.array([0.5 * back, 0.0]), np.array([0.5 * (depth - back), half_width])


def on_seat(prop: PropSpec, xy: np.ndarray, margin: float) -> np.ndarray:
    centre, half = seat_rectangle(prop)
    return np.all(np.abs(to_prop_frame(prop, xy) - centre) <= half + margin, axis=-1)


def footprint_distance(prop: PropSpec, xy: np.ndarray) -> np.ndarray:
    """Horizontal distance from points (..., 2) to the prop's footprint rectangle (0 inside)."""
    local = np.abs(to_prop_frame(prop, xy))
    outside = np.maximum(local - 0.5 * np.array(prop.size[:2]), 0.0)
    return np.linalg.norm(outside, axis=-1)


def footprint_radius(prop: PropSpec) -> float:
    """The circle around the footprint (a ball's radius for the ball)."""
    return 0.5 * prop.size[0] if prop.kind == "ball" else 0.5 * math.hypot(prop.size[0], prop.size[1])


def longest_run(mask: np.ndarray, dt: float) -> float:
    """Duration (s) of the longest run of consecutive True samples."""
    best = run = 0
    for value in np.asarray(mask, dtype=bool):
        run = run + 1 if value else 0
        best = max(best, run)
    return best * dt


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between 2-D vectors a (..., 2) and a unit vector b (2,)."""
    norm = np.linalg.norm(a, axis=-1)
    cos = np.divide(a @ b, norm, out=np.full(norm.shape, -1.0), where=norm > 0)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _speed(points: np.ndarray, time: np.ndarray) -> np.ndarray:
    """Horizontal speed (T,) of points (T, 3)."""
    return np.linalg.norm(np.gradient(points[:, :2], time, axis=0), axis=-1)


# ---------------------------------------------------------------- shared checks
def _fall(body: BodyTrack, th: Thresholds) -> Verdict | None:
    low = np.flatnonzero(body.pelvis[:, 2] < th.fall_pelvis_height)
    tilted = np.flatnonzero(body.tilt > th.fall_tilt)
    first = min([a[0] for a in (low, tilted) if a.size], default=None)
    if first is None:
        return None
    return Verdict(False, f"fell at {body.time[first]:.2f} s (pelvis {body.pelvis[first, 2]:.2f} m, "
                          f"torso tilt {math.degrees(body.tilt[first]):.0f} deg)",
                   {"fall_time": float(body.time[first])})


def _unsafe(body: BodyTrack, props: PropTrack, th: Thresholds) -> Verdict | None:
    over = np.flatnonzero(props.max_force > th.unsafe_force)
    if not over.size:
        return None
    i = over[0]
    return Verdict(False, f"unsafe collision at {body.time[i]:.2f} s: {props.max_force[i]:.0f} N against a prop "
                          f"(limit {th.unsafe_force:.0f} N)", {"max_prop_force": float(props.max_force.max())})


def _stop_near_chair(goal: TaskGoal, body: BodyTrack, th: Thresholds) -> Verdict:
    prop = goal.prop
    centre = np.array([prop.x, prop.y])
    last = body.pelvis[-1, :2]
    gap = float(np.linalg.norm(centre - last) - footprint_radius(prop))
    bearing = math.atan2(*(centre - last)[::-1])
    facing = float(abs(_wrap(bearing - body.heading[-1])))
    window = body.time >= body.time[-1] - th.stop_window
    speed = float(_speed(body.pelvis, body.time)[window].mean())
    details = {"gap": gap, "facing_error": facing, "final_speed": speed}
    if gap > th.nav_distance:
        return Verdict(False, f"stopped {gap:.2f} m from the chair (at most {th.nav_distance} m)", details)
    if facing > th.facing_angle:
        return Verdict(False, f"not facing the chair ({math.degrees(facing):.0f} deg off)", details)
    if speed > th.stop_speed:
        return Verdict(False, f"still moving at the end ({speed:.2f} m/s)", details)
    return Verdict(True, f"stopped {gap:.2f} m from the chair, facing it", details)


def _reached_goal(goal: TaskGoal, body: BodyTrack, th: Thresholds) -> tuple[bool, float]:
    distance = np.linalg.norm(body.pelvis[:, :2] - np.asarray(goal.goal_xy), axis=-1)
    return bool(np.any(distance <= th.goal_radius)), float(distance.min())


# ---------------------------------------------------------------- physical judge
def judge_physical(goal: TaskGoal, body: BodyTrack, props: PropTrack, th: Thresholds | None = None) -> Verdict:
    """Success of a simulated trial: no fall, no unsafe collision, and the task's outcome in the physics."""
    th = th or Thresholds()
    if len(props.position) != len(body.time):
        raise ValueError(f"the prop track has {len(props.position)} samples, the body track {len(body.time)}")
    for failure in (_fall(body, th), _unsafe(body, props, th)):
        if failure is not None:
            return failure
    task, prop = goal.task, goal.prop
    if task == "obstacle_avoidance":
        touched = np.flatnonzero(props.target_force > th.touch_force)
        reached, closest = _reached_goal(goal, body, th)
        if touched.size:
            return Verdict(False, f"touched the obstacle at {body.time[touched[0]]:.2f} s", {"closest_to_goal": closest})
        if not reached:
            return Verdict(False, f"did not reach the goal region ({closest:.2f} m away at best)",
                           {"closest_to_goal": closest})
        return Verdict(True, "reached the goal without touching the obstacle", {"closest_to_goal": closest})
    if task == "ball_kicking":
        moved = props.position[:, :2] - props.position[0, :2]
        distance = np.linalg.norm(moved, axis=-1)
        angle = _angle_between(moved, goal.kick_direction)
        good = (distance >= th.ball_distance) & (angle <= th.ball_angle)
        far = int(np.argmax(distance))
        details = {"ball_distance": float(distance[far]), "ball_angle": float(angle[far])}
        if good.any():
            return Verdict(True, f"the ball travelled {distance[far]:.2f} m, "
                                 f"{math.degrees(angle[np.argmax(good)]):.0f} deg off the direction", details)
        if distance[far] < th.ball_distance:
            return Verdict(False, f"the ball travelled {distance[far]:.2f} m (at least {th.ball_distance} m)", details)
        return Verdict(False, f"the ball went {math.degrees(angle[far]):.0f} deg off the direction "
                              f"(at most {math.degrees(th.ball_angle):.0f})", details)
    if task in SITTING_TASKS:
        dt = float(np.median(body.dt))
        over = on_seat(prop, body.pelvis[:, :2], th.seat_margin)
        supported = props.support_force >= th.seat_support_fraction * props.robot_weight
        held = longest_run(over & supported, dt)
        details = {"seated_time": held, "time_over_seat": float(over.sum() * dt),
                   "max_support_fraction": float(props.support_force.max() / props.robot_weight)}
        if held >= th.sit_duration - 0.5 * dt:
            return Verdict(True, f"sat on the {prop.kind} for {held:.1f} s", details)
        if not over.any():
            return Verdict(False, f"the pelvis never came over the {prop.kind}'s seat", details)
        return Verdict(False, f"sat on the {prop.kind} for {held:.1f} s (at least {th.sit_duration} s)", details)
    if task == "box_moving":
        half_height = 0.5 * prop.size[2]
        bottom = props.position[:, 2] - half_height  # the box may tilt: its centre's height stands in
        lifted = bool(np.any(bottom >= th.box_lift))
        end = props.position[-1]
        off = float(np.linalg.norm(end[:2] - np.asarray(goal.goal_xy)))
        window = body.time >= body.time[-1] - th.stop_window
        speed = float(np.linalg.norm(np.gradient(props.position, body.time, axis=0), axis=-1)[window].mean())
        details = {"max_lift": float(bottom.max()), "distance_to_target": off, "final_box_speed": speed}
        if not lifted:
            return Verdict(False, f"the box was not lifted (at most {bottom.max():.2f} m off the floor)", details)
        if bottom[-1] > th.box_rest_height or speed > th.box_rest_speed:
            return Verdict(False, "the box was not set down by the end", details)
        if off > th.box_target:
            return Verdict(False, f"the box was set down {off:.2f} m from the target (at most {th.box_target} m)",
                           details)
        return Verdict(True, f"the box was lifted and set down {off:.2f} m from the target", details)
    return _stop_near_chair(goal, body, th)


# ---------------------------------------------------------------- kinematic judge
def judge_kinematic(goal: TaskGoal, body: BodyTrack, th: Thresholds | None = None) -> Verdict:
    """Whether a reference motion itself performs the task (no physics: props stay where they are)."""
    th = th or Thresholds()
    task, prop = goal.task, goal.prop
    if task == "obstacle_avoidance":
        points = {"pelvis": body.pelvis[:, None, :2], "wrists": body.wrists[..., :2], "feet": body.feet[..., :2]}
        for name, xy in points.items():
            clearance = footprint_distance(prop, xy) - th.body_radius[name]
            if np.any(clearance < 0):
                i = int(np.argmax(np.any(clearance < 0, axis=-1)))
                return Verdict(False, f"the reference's {name} pass through the obstacle at {body.time[i]:.2f} s")
        reached, closest = _reached_goal(goal, body, th)
        if not reached:
            return Verdict(False, f"the reference does not reach the goal region ({closest:.2f} m away at best)",
                           {"closest_to_goal": closest})
        return Verdict(True, "the reference reaches the goal around the obstacle", {"closest_to_goal": closest})
    if task == "ball_kicking":
        ball = np.array([prop.x, prop.y])
        direction = goal.kick_direction
        best = {"closest_foot": math.inf}
        for side in range(2):
            foot = body.feet[:, side]
            velocity = np.gradient(foot[:, :2], body.time, axis=0)
            near = np.linalg.norm(foot[:, :2] - ball, axis=-1) <= footprint_radius(prop) + th.foot_reach
            speed = np.linalg.norm(velocity, axis=-1)
            aimed = _angle_between(velocity, direction) <= th.ball_angle
            best["closest_foot"] = min(best["closest_foot"], float(np.linalg.norm(foot[:, :2] - ball, axis=-1).min()))
            if np.any(near & aimed & (speed >= th.kick_speed)):
                return Verdict(True, f"the reference's {('left', 'right')[side]} foot swings through the ball", best)
        return Verdict(False, "no foot of the reference swings through the ball towards the direction", best)
    if task in SITTING_TASKS:
        dt = float(np.median(body.dt))
        over = on_seat(prop, body.pelvis[:, :2], th.seat_margin)
        above = body.pelvis[:, 2] - prop.seat_height
        seated = over & (above >= th.seated_height[0]) & (above <= th.seated_height[1])
        held = longest_run(seated, dt)
        details = {"seated_time": held}
        if held >= th.sit_duration - 0.5 * dt:
            return Verdict(True, f"the reference sits on the {prop.kind} for {held:.1f} s", details)
        if not over.any():
            return Verdict(False, f"the reference's pelvis never comes over the {prop.kind}'s seat", details)
        return Verdict(False, f"the reference sits on the {prop.kind} for {held:.1f} s (at least {th.sit_duration} s)",
                       details)
    if task == "box_moving":
        return _kinematic_box(goal, body, th)
    verdict = _stop_near_chair(goal, body, th)
    return Verdict(verdict.success, "the reference " + verdict.reason, verdict.details)


def _kinematic_box(goal: TaskGoal, body: BodyTrack, th: Thresholds) -> Verdict:
    """The box follows the hands' midpoint from the grasp (hands within reach of it) to the release."""
    prop = goal.prop
    centre = np.array([prop.x, prop.y, 0.5 * prop.size[2]])
    hands = body.wrists.mean(axis=1)
    reach = np.linalg.norm(hands - centre, axis=-1)
    if not np.any(reach <= th.box_reach):
        return Verdict(False, f"the reference's hands do not reach the box ({reach.min():.2f} m at best)",
                       {"closest_hands": float(reach.min())})
    grasp = int(np.argmax(reach <= th.box_reach))
    rise = hands[grasp:, 2] - hands[grasp, 2]
    if not np.any(rise >= th.box_lift):
        return Verdict(False, "the reference's hands do not lift the box", {"max_rise": float(rise.max())})
    top = grasp + int(np.argmax(rise >= th.box_lift))
    down = np.flatnonzero(hands[top:, 2] - hands[grasp, 2] <= th.box_rest_height)
    release = top + int(down[0]) if down.size else len(hands) - 1
    carried = centre[:2] + hands[release, :2] - hands[grasp, :2]
    off = float(np.linalg.norm(carried - np.asarray(goal.goal_xy)))
    details = {"distance_to_target": off, "set_down": float(bool(down.size))}
    if not down.size:
        return Verdict(False, "the reference never sets the box down", details)
    if off > th.box_target:
        return Verdict(False, f"the reference sets the box down {off:.2f} m from the target", details)
    return Verdict(True, f"the reference carries the box to {off:.2f} m from the target", details)
