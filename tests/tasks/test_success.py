"""Task success criteria driven by scripted states: one trial that passes and near misses that fail."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zerowbc_envs.scene.props import PropSpec
from zerowbc_envs.tasks.interaction.success import (
    BodyTrack,
    PropTrack,
    TaskGoal,
    Thresholds,
    footprint_distance,
    judge_kinematic,
    judge_physical,
    seat_rectangle,
)

DT = 0.02
WEIGHT = 327.0
TH = Thresholds()


def walk(points, seconds: float = 4.0, height: float = 0.78, hold: float = 1.0) -> BodyTrack:
    """The pelvis along a polyline at constant speed, then standing still; upright; heading along the path."""
    points = np.asarray(points, dtype=float)
    n = int(seconds / DT)
    lengths = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    s = np.linspace(0.0, lengths[-1], n)
    xy = np.stack([np.interp(s, lengths, points[:, k]) for k in range(2)], axis=1)
    xy = np.vstack((xy, np.repeat(xy[-1:], int(hold / DT), axis=0)))
    step = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    heading[n:] = heading[n - 1]
    return body(xy, np.full(len(xy), height), heading)


def body(xy: np.ndarray, z: np.ndarray, heading: np.ndarray, tilt: np.ndarray | None = None) -> BodyTrack:
    t = len(xy)
    pelvis = np.column_stack((xy, z))
    side = np.stack((-np.sin(heading), np.cos(heading), np.zeros(t)), axis=1)
    wrists = np.stack((pelvis + 0.2 * side, pelvis - 0.2 * side), axis=1) + [0, 0, 0.05]
    feet = np.stack((pelvis + 0.1 * side, pelvis - 0.1 * side), axis=1)
    feet[..., 2] = 0.04
    return BodyTrack(time=np.arange(t) * DT, pelvis=pelvis, heading=heading,
                     tilt=np.zeros(t) if tilt is None else tilt, wrists=wrists, feet=feet)


def still_props(prop: PropSpec, t: int, **forces) -> PropTrack:
    zeros = np.zeros(t)
    return PropTrack(position=np.tile(prop.body_pos(), (t, 1)), support_force=forces.get("support", zeros),
                     target_force=forces.get("target", zeros), max_force=forces.get("max", zeros), robot_weight=WEIGHT)


# ---------------------------------------------------------------- geometry
def test_seat_rectangle_and_footprint_distance_by_hand():
    sofa = PropSpec("sofa", x=1.0, y=2.0, yaw=math.pi / 2, size=(0.9, 2.0, 0.85), seat_height=0.42)
    centre, half = seat_rectangle(sofa)
    # Backrest 0.2 m deep at the back: the seat spans x in [-0.25, 0.45] -> centre 0.1, half depth 0.35;
    # arms 0.18 m each side: half width 1.0 - 0.18.
    np.testing.assert_allclose(centre, [0.1, 0.0])
    np.testing.assert_allclose(half, [0.35, 0.82])
    box = PropSpec("box", x=0.0, y=0.0, yaw=0.0, size=(0.4, 0.2, 0.3))
    np.testing.assert_allclose(footprint_distance(box, np.array([[0.5, 0.0], [0.0, 0.0], [0.5, 0.4]])),
                               [0.3, 0.0, math.hypot(0.3, 0.3)])


# ---------------------------------------------------------------- falls and collisions
def test_a_fall_fails_any_task_and_says_when():
    obstacle = PropSpec("obstacle", x=1.5, y=1.0, size=(0.4, 0.4, 0.8), style="block")
    goal = TaskGoal("obstacle_avoidance", obstacle, goal_xy=(3.0, 0.0))
    track = walk([(0, 0), (3.0, 0.0)])
    props = still_props(obstacle, len(track.time))
    assert judge_physical(goal, track, props).success
    fallen = body(track.pelvis[:, :2], np.where(track.time > 2.0, 0.2, 0.78), track.heading)
    verdict = judge_physical(goal, fallen, props)
    assert not verdict.success and verdict.reason.startswith("fell at 2.0")
    tilted = body(track.pelvis[:, :2], track.pelvis[:, 2], track.heading,
                  tilt=np.where(track.time > 1.0, math.radians(75), 0.0))
    assert not judge_physical(goal, tilted, props).success


def test_an_impact_above_the_force_limit_is_an_unsafe_collision():
    obstacle = PropSpec("obstacle", x=1.5, y=1.0, size=(0.4, 0.4, 0.8), style="block")
    goal = TaskGoal("obstacle_avoidance", obstacle, goal_xy=(3.0, 0.0))
    track = walk([(0, 0), (3.0, 0.0)])
    t = len(track.time)
    below = still_props(obstacle, t, max=np.full(t, TH.unsafe_force - 1))
    assert judge_physical(goal, track, below).success  # a distractor touched, below the limit
    spike = np.zeros(t)
    spike[50] = TH.unsafe_force + 1
    verdict = judge_physical(goal, track, still_props(obstacle, t, max=spike))
    assert not verdict.success and "unsafe collision" in verdict.reason


# ---------------------------------------------------------------- obstacle avoidance
def test_obstacle_avoidance():
    obstacle = PropSpec("obstacle", x=1.5, y=0.0, size=(0.4, 0.4, 0.8), style="block")
    goal = TaskGoal("obstacle_avoidance", obstacle, goal_xy=(3.0, 0.0))
    around = walk([(0, 0), (1.5, 0.7), (3.0, 0.0)])
    t = len(around.time)
    assert judge_physical(goal, around, still_props(obstacle, t)).success
    assert judge_kinematic(goal, around).success
    touch = np.zeros(t)
    touch[60] = 5.0
    assert "touched the obstacle" in judge_physical(goal, around, still_props(obstacle, t, target=touch)).reason
    short = walk([(0, 0), (1.5, 0.7), (2.4, 0.2)])  # 0.6 m short of the goal: outside its 0.5 m region
    assert "did not reach the goal" in judge_physical(goal, short, still_props(obstacle, len(short.time))).reason
    through = walk([(0, 0), (3.0, 0.0)])  # straight through the obstacle
    assert "through the obstacle" in judge_kinematic(goal, through).reason
    grazing = walk([(0, 0), (1.5, 0.30), (3.0, 0.0)])  # pelvis 0.10 m from its face: the body radius is 0.15
    assert not judge_kinematic(goal, grazing).success


# ---------------------------------------------------------------- ball kicking
def _ball_props(ball: PropSpec, end_xy, t: int) -> PropTrack:
    pos = np.tile(ball.body_pos(), (t, 1))
    pos[t // 2:, :2] = np.linspace(pos[0, :2], end_xy, t - t // 2)
    return PropTrack(pos, np.zeros(t), np.zeros(t), np.zeros(t), WEIGHT)


def test_ball_kicking():
    ball = PropSpec("ball", x=1.5, y=0.0, size=(0.22,) * 3)
    goal = TaskGoal("ball_kicking", ball)  # intended: from the start (origin) to the ball, +x
    track = walk([(0, 0), (1.2, 0.0)])
    t = len(track.time)
    assert judge_physical(goal, track, _ball_props(ball, (2.6, 0.3), t)).success  # 1.14 m, 15 deg
    assert "0.90 m" in judge_physical(goal, track, _ball_props(ball, (2.4, 0.0), t)).reason
    wide = _ball_props(ball, (1.5 + 1.2 * math.cos(math.radians(50)), 1.2 * math.sin(math.radians(50))), t)
    assert "50 deg off" in judge_physical(goal, track, wide).reason


def test_ball_kicking_kinematic_needs_a_fast_foot_through_the_ball():
    ball = PropSpec("ball", x=1.5, y=0.0, size=(0.22,) * 3)
    goal = TaskGoal("ball_kicking", ball)
    track = walk([(0, 0), (1.2, 0.0)], seconds=4.0)
    assert not judge_kinematic(goal, track).success  # the feet stop 0.3 m before the ball
    kick = body(track.pelvis[:, :2], track.pelvis[:, 2], track.heading)
    swing = np.arange(100, 110)
    kick.feet[swing, 1, 0] = np.linspace(1.1, 1.6, len(swing))  # 0.5 m in 0.2 s: 2.5 m/s through the ball
    kick.feet[swing, 1, 1] = 0.0
    assert judge_kinematic(goal, kick).success
    slow = body(track.pelvis[:, :2], track.pelvis[:, 2], track.heading)
    creep = np.arange(100, 200)
    slow.feet[creep, 1, 0] = np.linspace(1.1, 1.6, len(creep))  # 0.25 m/s: a touch, not a kick
    slow.feet[creep, 1, 1] = 0.0
    assert not judge_kinematic(goal, slow).success


# ---------------------------------------------------------------- sitting
def _sit_track(seat_xy, seated_s: float, seat_z: float = 0.42) -> BodyTrack:
    stand = walk([(0, 0), seat_xy], seconds=3.0, hold=0.0)
    n = int(seated_s / DT) + 1
    xy = np.vstack((stand.pelvis[:, :2], np.repeat(stand.pelvis[-1:, :2], n, axis=0)))
    z = np.r_[stand.pelvis[:, 2], np.full(n, seat_z + 0.1)]
    heading = np.r_[stand.heading, np.full(n, stand.heading[-1] + math.pi)]
    return body(xy, z, heading)


@pytest.mark.parametrize("task", ["sofa_sitting", "chair_sitting"])
def test_sitting(task):
    kind = "sofa" if task == "sofa_sitting" else "chair"
    size = (0.9, 1.8, 0.85) if kind == "sofa" else (0.5, 0.5, 0.9)
    seat = PropSpec(kind, x=2.0, y=0.0, yaw=math.pi, size=size, seat_height=0.42,
                    style="four_legs" if kind == "chair" else "")
    goal = TaskGoal(task, seat)
    centre = 2.0 - seat_rectangle(seat)[0][0]  # the seat's centre in the world (front faces -x)
    track = _sit_track((centre, 0.0), seated_s=2.5)
    t = len(track.time)
    seated = track.pelvis[:, 2] < 0.6
    support = np.where(seated, 0.9 * WEIGHT, 0.0)
    assert judge_physical(goal, track, still_props(seat, t, support=support)).success
    assert judge_kinematic(goal, track).success
    # Seated only 1.5 s: too short.
    short = _sit_track((centre, 0.0), seated_s=1.5)
    support_short = np.where(short.pelvis[:, 2] < 0.6, 0.9 * WEIGHT, 0.0)
    assert "at least 2.0 s" in judge_physical(goal, short, still_props(seat, len(short.time), support=support_short)).reason
    assert not judge_kinematic(goal, short).success
    # Over the seat but hovering (the seat carries less than a quarter of the weight).
    assert not judge_physical(goal, track, still_props(seat, t, support=np.where(seated, 0.2 * WEIGHT, 0.0))).success
    # Seated beside the seat (0.3 m past its side edge, beyond the 5 cm margin).
    half_width = seat_rectangle(seat)[1][1]
    beside = _sit_track((centre, half_width + 0.3), seated_s=2.5)
    verdict = judge_physical(goal, beside, still_props(seat, len(beside.time), support=support))
    assert not verdict.success and "never came over" in verdict.reason
    # A support interrupted for a moment: no 2 s without a break.
    broken = support.copy()
    broken[np.flatnonzero(seated)[60]] = 0.0
    assert not judge_physical(goal, track, still_props(seat, t, support=broken)).success


# ---------------------------------------------------------------- box moving
def _box_track(box: PropSpec, lift: float, end_xy, t: int, end_z: float | None = None) -> PropTrack:
    pos = np.tile(box.body_pos(), (t, 1))
    a, b = t // 3, 2 * t // 3
    pos[a:b, 2] += lift
    pos[a:b, :2] = np.linspace(pos[0, :2], end_xy, b - a)
    pos[b:, :2] = end_xy
    if end_z is not None:
        pos[b:, 2] = end_z
    return PropTrack(pos, np.zeros(t), np.zeros(t), np.zeros(t), WEIGHT)


def test_box_moving():
    box = PropSpec("box", x=1.0, y=0.0, size=(0.35, 0.35, 0.35))
    goal = TaskGoal("box_moving", box, goal_xy=(2.0, 1.0))
    track = walk([(0, 0), (0.7, 0.0), (1.8, 1.0)])
    t = len(track.time)
    assert judge_physical(goal, track, _box_track(box, 0.3, (2.1, 1.1), t)).success
    assert "not lifted" in judge_physical(goal, track, _box_track(box, 0.03, (2.1, 1.1), t)).reason  # pushed along
    assert "0.36 m from the target" in judge_physical(goal, track, _box_track(box, 0.3, (2.2, 1.3), t)).reason
    held = _box_track(box, 0.3, (2.1, 1.1), t, end_z=0.175 + 0.3)  # still in the hands at the end
    assert "not set down" in judge_physical(goal, track, held).reason


def test_box_moving_kinematic_follows_the_hands():
    box = PropSpec("box", x=1.0, y=0.0, size=(0.35, 0.35, 0.35))
    goal = TaskGoal("box_moving", box, goal_xy=(2.0, 1.0))

    def carry(to_xy, lift: float) -> BodyTrack:
        track = walk([(0, 0), (0.7, 0.0)], seconds=2.0, hold=0.0)
        n = len(track.time)
        xy = np.vstack((track.pelvis[:, :2], np.linspace((0.7, 0.0), to_xy, 100), np.repeat([to_xy], 100, axis=0)))
        out = body(xy, np.full(len(xy), 0.7), np.zeros(len(xy)))
        hands = np.tile([1.0, 0.0, 0.2], (len(xy), 1))
        hands[n:n + 100, :2] = np.linspace((1.0, 0.0), np.add(to_xy, (0.3, 0.0)), 100)
        hands[n:n + 100, 2] += lift * np.sin(np.linspace(0, np.pi, 100))
        hands[n + 100:, :2] = np.add(to_xy, (0.3, 0.0))
        hands[:n] = track.pelvis + [0.2, 0.0, 0.0]  # walking up, hands in front of the pelvis
        out.wrists[:] = hands[:, None] + np.array([[0, 0.18, 0], [0, -0.18, 0]])
        return out

    assert judge_kinematic(goal, carry((1.7, 1.0), 0.3)).success
    short = judge_kinematic(goal, carry((1.2, 1.0), 0.3))  # set down about 0.5 m before the target
    assert not short.success and short.details["distance_to_target"] == pytest.approx(0.5, abs=0.03)
    assert "do not lift" in judge_kinematic(goal, carry((1.7, 1.0), 0.02)).reason
    assert "do not reach the box" in judge_kinematic(goal, walk([(0, 0), (0.2, 0.0)])).reason


# ---------------------------------------------------------------- chair navigation
def test_chair_navigation():
    chair = PropSpec("chair", x=3.0, y=0.0, yaw=math.pi, size=(0.5, 0.5, 0.9), seat_height=0.45, style="pedestal")
    goal = TaskGoal("chair_navigation", chair)
    radius = 0.5 * math.hypot(0.5, 0.5)
    stop = 3.0 - radius - 0.4
    good = walk([(0, 0), (stop, 0.0)])
    t = len(good.time)
    assert judge_physical(goal, good, still_props(chair, t)).success
    assert judge_kinematic(goal, good).success
    far = walk([(0, 0), (3.0 - radius - 0.6, 0.0)])
    assert "0.60 m from the chair" in judge_physical(goal, far, still_props(chair, len(far.time))).reason
    turned = body(good.pelvis[:, :2], good.pelvis[:, 2], good.heading + np.where(good.time > 3.5, math.pi / 2, 0.0))
    assert "not facing" in judge_physical(goal, turned, still_props(chair, t)).reason
    moving = walk([(0, 0), (stop, 0.0)], hold=0.0)  # arrives at the last sample, still walking
    assert "still moving" in judge_physical(goal, moving, still_props(chair, len(moving.time))).reason


def test_goals_and_tracks_are_validated():
    with pytest.raises(ValueError, match="needs a sofa"):
        TaskGoal("sofa_sitting", PropSpec("box"))
    with pytest.raises(ValueError, match="needs goal_xy"):
        TaskGoal("box_moving", PropSpec("box"))
    with pytest.raises(ValueError, match="unknown task"):
        TaskGoal("dancing", PropSpec("box"))
    with pytest.raises(ValueError, match="shape"):
        BodyTrack(time=np.arange(3.0), pelvis=np.zeros((2, 3)), heading=np.zeros(3), tilt=np.zeros(3),
                  wrists=np.zeros((3, 2, 3)), feet=np.zeros((3, 2, 3)))
    with pytest.raises(ValueError, match="finite"):
        Thresholds(unsafe_force=float("nan"))
