"""Task layouts of the synthetic egocentric dataset as pure data.

A :class:`Scene` says where the human (and the robot that will imitate them) starts, which prop
stands where, and the point the task is about. It holds no MuJoCo objects; the scene builder
turns it into props and the procedural generator (:mod:`generation.data.procedural`) into a
human motion.

World frame: Z-up, metres, yaw about +z, yaw 0 faces +x (the robot's frame). An object's yaw is
its *front* direction: a seat's front (the side one sits down from, away from the backrest),
a box's or obstacle's first footprint axis; ``object_size`` is (depth along the front
direction, width across it, height). A ball's size is its diameter thrice.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

TASKS: tuple[str, ...] = (
    "navigate", "avoid_obstacle", "kick_ball", "sit", "carry_box", "idle", "arm_raise", "wave", "turn_in_place",
)
OBJECT_KINDS: tuple[str, ...] = ("ball", "sofa", "chair", "box", "obstacle", "none")
# Which props a task may use (navigation goes to any visible prop, or to a floor marker).
TASK_OBJECTS: dict[str, tuple[str, ...]] = {
    "navigate": ("sofa", "chair", "box", "ball", "none"),
    "avoid_obstacle": ("obstacle",),
    "kick_ball": ("ball",),
    "sit": ("sofa", "chair"),
    "carry_box": ("box",),
    "idle": ("none",),
    "arm_raise": ("none",),
    "wave": ("none",),
    "turn_in_place": ("none",),
}
COLORS: tuple[str, ...] = ("red", "blue", "green", "yellow", "orange", "white", "black", "grey", "brown", "purple")
ARM_SIDES: tuple[str, ...] = ("left", "right", "both")
ARM_RAISE_STYLES: tuple[str, ...] = ("forward", "sideways", "overhead")

# Seat geometry: surface height ranges (the issue's ~0.42 m sofa, ~0.45 m chair) and backrest depth.
SEAT_HEIGHT = {"sofa": (0.40, 0.44), "chair": (0.43, 0.47)}
BACKREST_DEPTH = {"sofa": 0.20, "chair": 0.06}
# Height of the SMPL pelvis joint above the seat surface when seated upright (the pelvis joint lies
# about this far above the sitting bones of the neutral body). Seated pelvis height = seat + this.
PELVIS_ABOVE_SEAT = 0.13

# Egocentric visibility: props are sampled this far ahead and within this bearing of the start view.
OBJECT_DISTANCE = (1.5, 4.0)
OBJECT_BEARING = np.deg2rad(40.0)


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position (m) and yaw (rad) in the Z-up world."""

    x: float
    y: float
    yaw: float = 0.0

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def forward(self) -> np.ndarray:
        return np.array([np.cos(self.yaw), np.sin(self.yaw)])

    @property
    def left(self) -> np.ndarray:
        return np.array([-np.sin(self.yaw), np.cos(self.yaw)])


@dataclass(frozen=True)
class Scene:
    """One task layout.

    task: one of :data:`TASKS`.
    start: where the human (and the robot) stands at frame 0, and their heading.
    object_kind: one of :data:`OBJECT_KINDS` allowed for the task (:data:`TASK_OBJECTS`).
    object_pose: the prop's planar pose (None when there is none); yaw is its front direction.
    object_size: (depth, width, height) in metres in the prop's frame; a ball's is its diameter.
    target: the goal point on the floor: where navigation ends (the pelvis), the obstacle
        detour ends, the box is put down (its centre), the pelvis sits (over the seat).
    color: the prop's colour word; target_color: a floor marker's colour when the target is a
        marker (navigation without a prop, box drop-off), else "".
    seat_height: the seat surface height (sofa/chair), else 0.
    side: "left"/"right"/"both" for arm raises and waves, the kicking foot for kicks, else "".
    style: the arm-raise style (:data:`ARM_RAISE_STYLES`), else "".
    turn_angle: signed turn for turn_in_place (rad, positive = to the left), else 0.
    """

    task: str
    start: Pose2D
    object_kind: str = "none"
    object_pose: Pose2D | None = None
    object_size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target: tuple[float, float] | None = None
    color: str = ""
    target_color: str = ""
    seat_height: float = 0.0
    side: str = ""
    style: str = ""
    turn_angle: float = 0.0

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; expected one of {TASKS}")
        if self.object_kind not in TASK_OBJECTS[self.task]:
            raise ValueError(f"task {self.task!r} takes objects {TASK_OBJECTS[self.task]}, got {self.object_kind!r}")
        if (self.object_kind == "none") != (self.object_pose is None):
            raise ValueError("object_pose must be given exactly when there is an object")
        if self.object_kind != "none" and min(self.object_size) <= 0:
            raise ValueError(f"object_size must be positive, got {self.object_size}")
        if self.task in ("navigate", "avoid_obstacle", "sit", "carry_box") and self.target is None:
            raise ValueError(f"task {self.task!r} needs a target point")
        if self.task == "sit" and not 0.2 < self.seat_height < 0.8:
            raise ValueError(f"seat_height {self.seat_height} is not a seat height")
        if self.task in ("arm_raise", "wave") and self.side not in ARM_SIDES:
            raise ValueError(f"{self.task} needs side in {ARM_SIDES}, got {self.side!r}")
        if self.task == "wave" and self.side == "both":
            raise ValueError("wave takes one hand")
        if self.task == "kick_ball" and self.side not in ("left", "right"):
            raise ValueError(f"kick_ball needs the kicking foot 'left' or 'right', got {self.side!r}")
        if self.task == "arm_raise" and self.style not in ARM_RAISE_STYLES:
            raise ValueError(f"arm_raise needs style in {ARM_RAISE_STYLES}, got {self.style!r}")

    @property
    def object_radius(self) -> float:
        """Radius of the circle around the prop's footprint (0 without a prop)."""
        if self.object_pose is None:
            return 0.0
        if self.object_kind == "ball":
            return 0.5 * self.object_size[0]
        return 0.5 * float(np.hypot(self.object_size[0], self.object_size[1]))

    @property
    def target_xy(self) -> np.ndarray:
        if self.target is None:
            raise ValueError(f"task {self.task!r} has no target")
        return np.asarray(self.target, dtype=float)

    @property
    def seated_pelvis_height(self) -> float:
        """Pelvis joint height (m) of a person seated on this scene's seat."""
        return self.seat_height + PELVIS_ABOVE_SEAT

    def seat_surface(self) -> tuple[np.ndarray, np.ndarray]:
        """The seat surface rectangle's centre (x, y) and half extents (depth, width) in the seat frame."""
        if self.object_kind not in ("sofa", "chair") or self.object_pose is None:
            raise ValueError("not a seat")
        depth, width, _ = self.object_size
        seat_depth = depth - BACKREST_DEPTH[self.object_kind]
        # The seat surface runs from the front edge back to the backrest.
        centre = self.object_pose.xy + self.object_pose.forward * (0.5 * depth - 0.5 * seat_depth)
        return centre, np.array([0.5 * seat_depth, 0.5 * width])

    def in_footprint(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (..., 2) lie inside the prop's footprint rectangle grown by ``margin``."""
        if self.object_pose is None:
            return np.zeros(np.shape(xy)[:-1], dtype=bool)
        local = _to_local(self.object_pose, xy)
        half = 0.5 * np.array(self.object_size[:2]) + margin
        return np.all(np.abs(local) <= half, axis=-1)


def _to_local(pose: Pose2D, xy: np.ndarray) -> np.ndarray:
    d = np.asarray(xy, dtype=float) - pose.xy
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    return np.stack((c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]), axis=-1)


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _ahead(start: Pose2D, distance: float, bearing: float) -> np.ndarray:
    return start.xy + distance * np.array([np.cos(start.yaw + bearing), np.sin(start.yaw + bearing)])


def sample_scene(task: str, rng: np.random.Generator, object_kind: str | None = None) -> Scene:
    """A random layout for ``task``; ``object_kind`` picks the prop where the task allows several.

    Props stand 1.5-4 m ahead within +-40 degrees of the start heading, so that the start
    egocentric view shows them; seats and boxes turn a face towards the person.
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")
    kinds = TASK_OBJECTS[task]
    kind = object_kind if object_kind is not None else kinds[int(rng.integers(len(kinds)))]
    if kind not in kinds:
        raise ValueError(f"task {task!r} takes objects {kinds}, got {kind!r}")
    start = Pose2D(float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-np.pi, np.pi)))
    color = COLORS[int(rng.integers(len(COLORS)))]
    marker = COLORS[int(rng.integers(len(COLORS)))]
    bearing = float(rng.uniform(-OBJECT_BEARING, OBJECT_BEARING))
    common = {"task": task, "start": start}

    if task == "navigate":
        if kind == "none":
            target = _ahead(start, rng.uniform(2.0, 4.5), bearing)
            return Scene(**common, target=tuple(target), target_color=marker)
        distance = rng.uniform(2.2, OBJECT_DISTANCE[1])
        size = sample_object_size(kind, rng)
        centre = _ahead(start, distance, bearing)
        toward_start = start.xy - centre
        toward_start /= np.linalg.norm(toward_start)
        yaw = float(np.arctan2(toward_start[1], toward_start[0]) + rng.uniform(-0.5, 0.5))
        scene = Scene(**common, object_kind=kind, object_pose=Pose2D(*centre, _wrap(yaw)), object_size=size,
                      color=color, seat_height=sample_seat_height(kind, rng), target=(0.0, 0.0))
        # Stop in front of the prop, on the side facing the start.
        target = centre + toward_start * (scene.object_radius + rng.uniform(0.35, 0.5))
        return _replace_target(scene, target)

    if task == "avoid_obstacle":
        distance = rng.uniform(1.6, 2.4)
        bearing = float(rng.uniform(-0.25, 0.25))
        centre = _ahead(start, distance, bearing)
        size = sample_object_size("obstacle", rng)
        beyond = _ahead(start, distance + rng.uniform(1.4, 2.0), bearing + rng.uniform(-0.12, 0.12))
        return Scene(**common, object_kind="obstacle", object_pose=Pose2D(*centre, float(rng.uniform(-np.pi, np.pi))),
                     object_size=size, color=color, target=tuple(beyond))

    if task == "kick_ball":
        diameter = rng.uniform(0.18, 0.24)
        centre = _ahead(start, rng.uniform(1.5, 4.0), bearing)
        return Scene(**common, object_kind="ball", object_pose=Pose2D(*centre, 0.0), object_size=(diameter,) * 3,
                     color=color, side=("left", "right")[int(rng.integers(2))])

    if task == "sit":
        size = sample_object_size(kind, rng)
        centre = _ahead(start, rng.uniform(2.2, 4.0), bearing)
        toward_start = start.xy - centre
        yaw = _wrap(float(np.arctan2(toward_start[1], toward_start[0]) + rng.uniform(-0.5, 0.5)))
        scene = Scene(**common, object_kind=kind, object_pose=Pose2D(*centre, yaw), object_size=size, color=color,
                      seat_height=sample_seat_height(kind, rng), target=(0.0, 0.0))
        seat_centre, half = scene.seat_surface()
        pose = scene.object_pose
        lateral = rng.uniform(-1.0, 1.0) * max(0.0, half[1] - 0.45) if kind == "sofa" else 0.0
        front_edge = seat_centre + pose.forward * half[0]
        pelvis = front_edge - pose.forward * min(0.3, 1.2 * half[0]) + pose.left * lateral
        return _replace_target(scene, pelvis)

    if task == "carry_box":
        size = sample_object_size("box", rng)
        distance = rng.uniform(1.5, 2.6)
        centre = _ahead(start, distance, bearing)
        to_box = np.arctan2(*(centre - start.xy)[::-1])
        # Drop-off marker 1.3-2.0 m from the box, ahead or to a side (not behind) as seen from the start
        # (the whole task then fits in 15 s).
        direction = to_box + rng.uniform(-1.6, 1.6)
        target = centre + rng.uniform(1.3, 2.0) * np.array([np.cos(direction), np.sin(direction)])
        # One face turned roughly towards the person (within +-30 degrees), as boxes are usually set down.
        yaw = to_box + np.pi + rng.uniform(-0.5, 0.5) + 0.5 * np.pi * int(rng.integers(4))
        return Scene(**common, object_kind="box", object_pose=Pose2D(*centre, _wrap(yaw)), object_size=size,
                     color=color, target=tuple(target), target_color=marker)

    if task == "idle":
        return Scene(**common)
    if task == "arm_raise":
        return Scene(**common, side=ARM_SIDES[int(rng.integers(3))],
                     style=ARM_RAISE_STYLES[int(rng.integers(len(ARM_RAISE_STYLES)))])
    if task == "wave":
        return Scene(**common, side=("left", "right")[int(rng.integers(2))])
    # turn_in_place: 60-180 degrees either way.
    angle = float(rng.uniform(np.deg2rad(60), np.pi)) * (1 if rng.random() < 0.5 else -1)
    return Scene(**common, turn_angle=angle)


def sample_object_size(kind: str, rng: np.random.Generator) -> tuple[float, float, float]:
    """A random (depth, width, height) in metres for a prop of ``kind``."""
    if kind == "sofa":
        return (float(rng.uniform(0.80, 0.95)), float(rng.uniform(1.5, 2.1)), float(rng.uniform(0.75, 0.9)))
    if kind == "chair":
        return (float(rng.uniform(0.46, 0.55)), float(rng.uniform(0.45, 0.55)), float(rng.uniform(0.85, 1.0)))
    if kind == "box":
        return (float(rng.uniform(0.28, 0.42)), float(rng.uniform(0.28, 0.42)), float(rng.uniform(0.30, 0.45)))
    if kind == "ball":
        d = float(rng.uniform(0.18, 0.24))
        return (d, d, d)
    if kind == "obstacle":
        return (float(rng.uniform(0.3, 0.6)), float(rng.uniform(0.3, 0.6)), float(rng.uniform(0.5, 1.2)))
    raise ValueError(f"no size for {kind!r}")


def sample_seat_height(kind: str, rng: np.random.Generator) -> float:
    """A random seat surface height (m) for a sofa or chair; 0 for other kinds (draws nothing then)."""
    if kind not in SEAT_HEIGHT:
        return 0.0
    low, high = SEAT_HEIGHT[kind]
    return float(rng.uniform(low, high))


def _replace_target(scene: Scene, target: np.ndarray) -> Scene:
    return replace(scene, target=(float(target[0]), float(target[1])))
