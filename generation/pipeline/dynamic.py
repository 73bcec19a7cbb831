"""The dynamic task variant: the task's prop is displaced sideways after the start.

The paper's stated limitation is open-loop execution in static scenes; this variant tests it. At
``PropMove.time_s`` (default 1.0 s) the task's prop jumps ``distance`` (0.5-1.0 m) sideways,
perpendicular to the line from the robot's start to the prop, to the side drawn from the trial's
seed; the other side is taken when the first would leave the room or run into another prop.

- In the physics a static prop (sofa, chair, obstacle: a mocap body) moves its ``mocap_pos``, a free
  one (box, ball) its free joint, at rest.
- The judge's goal follows the prop: :func:`moved_goal` gives the TaskGoal with the moved prop. The
  box's drop-off target and the obstacle course's goal stay where they were.
- The judge is not changed: the prop's recorded track before the move is shifted by the
  displacement (:func:`shift_before`), so the jump itself is not counted as the prop's travel
  (a ball must still be kicked 1 m from where it stood when kicked).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from generation.data.scene import Pose2D
from generation.data.scene_props import ROOM_MARGIN, compose_pose, footprint_radius
from generation.pipeline.tasks import Trial
from zerowbc_envs.scene.layout import ROOM_HALF_EXTENT, SceneSpec
from zerowbc_envs.scene.props import PropSpec
from zerowbc_envs.tasks.interaction.success import PropTrack, TaskGoal

MOVE_CODE = 29  # the displacement's random stream, apart from the trial's own
CLEARANCE = 0.2  # m between the moved prop's footprint circle and any other prop's


@dataclass(frozen=True)
class PropMove:
    """When (s after the start) and how far (m, drawn uniformly) the task's prop is displaced sideways."""

    time_s: float = 1.0
    distance: tuple[float, float] = (0.5, 1.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_s) and 0.0 < self.time_s <= 60.0):
            raise ValueError(f"PropMove.time_s must be in (0, 60] s, got {self.time_s}")
        low, high = self.distance
        if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high <= 3.0):
            raise ValueError(f"PropMove.distance must be (low, high) with 0 < low <= high <= 3 m, got {self.distance}")


@dataclass(frozen=True)
class Displacement:
    """A planned move of the trial's prop ``index``: by ``delta`` (m, start frame) at ``time_s``."""

    index: int
    delta: tuple[float, float]
    time_s: float

    def to_dict(self) -> dict:
        return {"prop": self.index, "delta": [round(v, 4) for v in self.delta], "time_s": self.time_s,
                "distance": round(math.hypot(*self.delta), 4)}


def plan_move(trial: Trial, move: PropMove) -> Displacement:
    """The displacement of the trial's task prop, fixed by the trial's seed."""
    index = trial.staged.index("target")
    if index is None:
        raise ValueError(f"{trial.task} seed {trial.seed}: the trial has no task prop to move")
    prop = trial.staged.spec.props[index]
    rng = np.random.default_rng([trial.seed, MOVE_CODE])
    distance = float(rng.uniform(*move.distance))
    side = 1.0 if rng.random() < 0.5 else -1.0
    ahead = np.array([prop.x, prop.y]) - np.array(trial.goal.start_xy)
    normal = np.array([-ahead[1], ahead[0]]) / max(float(np.linalg.norm(ahead)), 1e-9)
    options = [side * distance * normal, -side * distance * normal]
    others = [p for i, p in enumerate(trial.staged.spec.props) if i != index]
    fits = [d for d in options if _fits(moved_prop(prop, d), others, trial.origin)]
    delta = (fits or options)[0]  # when neither side is free, the drawn one (rare: a crowded room)
    return Displacement(index, (float(delta[0]), float(delta[1])), move.time_s)


def moved_prop(prop: PropSpec, delta) -> PropSpec:
    return dataclasses.replace(prop, x=prop.x + float(delta[0]), y=prop.y + float(delta[1]))


def moved_scene(spec: SceneSpec, move: Displacement) -> SceneSpec:
    props = list(spec.props)
    props[move.index] = moved_prop(props[move.index], move.delta)
    return dataclasses.replace(spec, props=tuple(props))


def moved_goal(goal: TaskGoal, move: Displacement) -> TaskGoal:
    """The goal after the move: the prop where it went; a goal point (course goal, drop-off) stays."""
    return dataclasses.replace(goal, prop=moved_prop(goal.prop, move.delta))


def shift_before(props: PropTrack, samples: int, move: Displacement) -> PropTrack:
    """The prop track with its first ``samples`` samples (before the move) shifted by the displacement."""
    position = props.position.copy()
    position[:samples, :2] += np.asarray(move.delta)
    return dataclasses.replace(props, position=position)


def _fits(prop: PropSpec, others: list[PropSpec], origin: Pose2D) -> bool:
    """Inside the room (a world-frame box) and clear of every other prop."""
    world = compose_pose(origin, Pose2D(prop.x, prop.y, prop.yaw))
    r = footprint_radius(prop)
    inside = all(abs(v) + r <= half - ROOM_MARGIN for v, half in zip((world.x, world.y), ROOM_HALF_EXTENT))
    return inside and all(math.hypot(o.x - prop.x, o.y - prop.y) >= footprint_radius(o) + r + CLEARANCE
                          for o in others)
