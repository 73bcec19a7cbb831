"""A task layout (:class:`Scene`) staged as props in a room (:class:`SceneSpec`), and moved between frames.

:func:`stage` turns the layout into props: the task's prop (its kind, pose, size, colour, seat
height, plus a random chair style or obstacle shape), a floor marker where the target is one
(navigation without a prop, the box's drop-off), optional distractor props, and a random room.
Each prop carries a role: ``target`` (the task's prop), ``marker``, ``distractor``.

Markers are ``marker`` props (:data:`MARKER_SIZE`, 5 mm high): seen in the image, without collision
in the physics.

Distractors keep out of the task's corridor (:func:`keep_out`): the strips the person walks
along (start -> prop -> target), a circle around where they turn or stand, the ball's roll path;
so the procedural motion, which knows only the task's prop, never walks through one, and none
stands between the camera and the task's prop. They are never chairs (the zero-shot category)
and never share the task prop's kind or the colours the instruction names, so the instruction
stays unambiguous.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from generation.data.scene import COLORS, Pose2D, Scene, sample_object_size, sample_seat_height
from zerowbc_envs.scene.layout import ROOM_HALF_EXTENT, RoomStyle, SceneSpec
from zerowbc_envs.scene.props import CHAIR_STYLES, OBSTACLE_SHAPES, PropSpec

ROLES: tuple[str, ...] = ("target", "marker", "distractor")
DISTRACTOR_KINDS: tuple[str, ...] = ("box", "ball", "obstacle", "sofa")  # never "chair"
MARKER_SIZE = (0.5, 0.5, 0.005)  # m: a plate seen from 4 m at chest height still spans a few pixel rows
BODY_MARGIN = 0.75  # m, half width of a walking person's strip (shoulders, arm swing, path bulge) plus room
ROOM_MARGIN = 0.3  # m, props keep this far inside the walls
DISTRACTOR_DISTANCE = (1.0, 5.0)  # m from the start
DISTRACTOR_BEARING = math.radians(75.0)  # most in view (the image spans about +-43 degrees), some beside
_PLACEMENT_TRIES = 40


@dataclass(frozen=True)
class StagedScene:
    """A task layout with its props (``spec.props``, roles alike ordered) and room, in one frame."""

    scene: Scene
    spec: SceneSpec
    roles: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.roles) != len(self.spec.props) or not set(self.roles) <= set(ROLES):
            raise ValueError(f"one role from {ROLES} per prop, got {self.roles} for {len(self.spec.props)} props")

    def index(self, role: str) -> int | None:
        """Index of the first prop with ``role`` (None when there is none)."""
        return self.roles.index(role) if role in self.roles else None

    def kinds(self) -> tuple[str, ...]:
        return tuple(p.kind for p in self.spec.props)


# ---------------------------------------------------------------------------- planar frames
def relative_pose(pose: Pose2D, origin: Pose2D) -> Pose2D:
    """``pose`` (world) expressed in the frame of ``origin`` (world)."""
    c, s = math.cos(origin.yaw), math.sin(origin.yaw)
    dx, dy = pose.x - origin.x, pose.y - origin.y
    return Pose2D(c * dx + s * dy, -s * dx + c * dy, _wrap(pose.yaw - origin.yaw))


def compose_pose(origin: Pose2D, pose: Pose2D) -> Pose2D:
    """``pose`` given in the frame of ``origin``, expressed in the world (the inverse of :func:`relative_pose`)."""
    c, s = math.cos(origin.yaw), math.sin(origin.yaw)
    return Pose2D(origin.x + c * pose.x - s * pose.y, origin.y + s * pose.x + c * pose.y, _wrap(origin.yaw + pose.yaw))


def _wrap(angle: float) -> float:
    return float((angle + math.pi) % (2 * math.pi) - math.pi)


def _map_scene(scene: Scene, f) -> Scene:
    target = None if scene.target is None else f(Pose2D(*scene.target))
    return replace(scene, start=f(scene.start),
                   object_pose=None if scene.object_pose is None else f(scene.object_pose),
                   target=None if target is None else (target.x, target.y))


def _map_prop(prop: PropSpec, f) -> PropSpec:
    pose = f(Pose2D(prop.x, prop.y, prop.yaw))
    return replace(prop, x=pose.x, y=pose.y, yaw=pose.yaw)


def express(staged: StagedScene, origin: Pose2D) -> StagedScene:
    """The staged scene in the frame of ``origin`` (the room's look is kept; its walls do not move)."""
    f = lambda pose: relative_pose(pose, origin)  # noqa: E731
    return StagedScene(_map_scene(staged.scene, f),
                       replace(staged.spec, props=tuple(_map_prop(p, f) for p in staged.spec.props)), staged.roles)


def place(staged: StagedScene, origin: Pose2D) -> StagedScene:
    """The staged scene given in the frame of ``origin``, put into the world."""
    f = lambda pose: compose_pose(origin, pose)  # noqa: E731
    return StagedScene(_map_scene(staged.scene, f),
                       replace(staged.spec, props=tuple(_map_prop(p, f) for p in staged.spec.props)), staged.roles)


# ---------------------------------------------------------------------------- staging
def task_prop(scene: Scene, rng: np.random.Generator) -> PropSpec | None:
    """The task's prop of ``scene`` (a chair gets a random style, an obstacle a random shape)."""
    if scene.object_pose is None:
        return None
    kind = scene.object_kind
    style = ""
    if kind == "chair":
        style = CHAIR_STYLES[int(rng.integers(len(CHAIR_STYLES)))]
    elif kind == "obstacle":
        style = OBSTACLE_SHAPES[int(rng.integers(len(OBSTACLE_SHAPES)))]
    pose = scene.object_pose
    return PropSpec(kind, pose.x, pose.y, pose.yaw, tuple(scene.object_size), seat_height=scene.seat_height,
                    style=style, color=scene.color or "grey")


def marker_prop(scene: Scene) -> PropSpec | None:
    """The floor marker at the target, for layouts whose target is a marker (it has a colour then)."""
    if not scene.target_color or scene.target is None:
        return None
    start = scene.start
    yaw = math.atan2(scene.target[1] - start.y, scene.target[0] - start.x)  # a face turned to the person
    return PropSpec("marker", float(scene.target[0]), float(scene.target[1]), _wrap(yaw), MARKER_SIZE,
                    color=scene.target_color)


def stage(scene: Scene, rng: np.random.Generator, distractors: int = 0, room: RoomStyle | None = None) -> StagedScene:
    """Props for ``scene``: its task prop, its marker, up to ``distractors`` distractor props, and a room.

    Distractors that find no free place in a few tries are left out, so there may be fewer.
    """
    props: list[PropSpec] = []
    roles: list[str] = []
    for prop, role in ((task_prop(scene, rng), "target"), (marker_prop(scene), "marker")):
        if prop is not None:
            props.append(prop)
            roles.append(role)
    for _ in range(distractors):
        prop = place_distractor(scene, props, rng)
        if prop is not None:
            props.append(prop)
            roles.append("distractor")
    room = RoomStyle.sample(rng) if room is None else room
    return StagedScene(scene, SceneSpec(props=tuple(props), room=room), tuple(roles))


def footprint_radius(prop: PropSpec) -> float:
    """Radius (m) of the circle around a prop's footprint."""
    if prop.kind == "ball":
        return 0.5 * prop.size[0]
    return 0.5 * math.hypot(prop.size[0], prop.size[1])


def keep_out(scene: Scene) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Strips (a, b, half width) of the floor the task uses; a == b makes a disc. World frame, metres."""
    start = scene.start.xy
    out = [(start, start, 1.0)]  # turning on the spot, arm movements
    obj = scene.object_pose.xy if scene.object_pose is not None else None
    r = scene.object_radius
    task = scene.task
    if task in ("idle", "arm_raise", "wave", "turn_in_place"):
        return [(start, start, 1.3)]
    if obj is not None:
        out.append((obj, obj, r + 0.6))
    if task == "kick_ball":
        direction = (obj - start) / max(float(np.linalg.norm(obj - start)), 1e-9)
        out += [(start, obj, BODY_MARGIN), (obj, obj + 2.0 * direction, 0.6)]  # the approach, the roll
        return out
    target = scene.target_xy
    if task == "avoid_obstacle":
        out += [(start, target, BODY_MARGIN + r + 0.55), (target, target, 1.0)]  # the detour's widest sweep
    elif task == "carry_box":
        out += [(start, obj, BODY_MARGIN), (obj, target, BODY_MARGIN + 0.2), (target, target, 0.9)]
    else:  # navigate, sit
        out += [(start, target, BODY_MARGIN), (target, target, 0.9)]
    return out


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    u = 0.0 if float(ab @ ab) < 1e-12 else float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + u * ab)))


def _inside_room(prop: PropSpec) -> bool:
    r = footprint_radius(prop)
    return abs(prop.x) + r <= ROOM_HALF_EXTENT[0] - ROOM_MARGIN and abs(prop.y) + r <= ROOM_HALF_EXTENT[1] - ROOM_MARGIN


def place_distractor(scene: Scene, others: list[PropSpec], rng: np.random.Generator) -> PropSpec | None:
    """One distractor prop clear of the task's strips and of ``others`` (None when no try fits)."""
    kinds = [k for k in DISTRACTOR_KINDS if k != scene.object_kind]
    named = {scene.color, scene.target_color}
    colors = [c for c in COLORS if c not in named]
    kind = kinds[int(rng.integers(len(kinds)))]
    color = colors[int(rng.integers(len(colors)))]
    size = sample_object_size(kind, rng)
    seat = sample_seat_height(kind, rng)
    style = OBSTACLE_SHAPES[int(rng.integers(len(OBSTACLE_SHAPES)))] if kind == "obstacle" else ""
    strips = keep_out(scene)
    for _ in range(_PLACEMENT_TRIES):
        distance = rng.uniform(*DISTRACTOR_DISTANCE)
        bearing = scene.start.yaw + rng.uniform(-DISTRACTOR_BEARING, DISTRACTOR_BEARING)
        xy = scene.start.xy + distance * np.array([math.cos(bearing), math.sin(bearing)])
        prop = PropSpec(kind, float(xy[0]), float(xy[1]), float(rng.uniform(-math.pi, math.pi)), size,
                        seat_height=seat, style=style, color=color)
        r = footprint_radius(prop)
        if not _inside_room(prop):
            continue
        if any(_segment_distance(xy, a, b) < w + r for a, b, w in strips):
            continue
        if any(math.hypot(o.x - prop.x, o.y - prop.y) < footprint_radius(o) + r + 0.3 for o in others):
            continue
        return prop
    return None


# ---------------------------------------------------------------------------- JSON
def scene_to_dict(scene: Scene) -> dict:
    return asdict(scene)


def scene_from_dict(data: dict) -> Scene:
    fields = dict(data)
    fields["start"] = Pose2D(**fields["start"])
    fields["object_pose"] = None if fields.get("object_pose") is None else Pose2D(**fields["object_pose"])
    fields["object_size"] = tuple(fields["object_size"])
    fields["target"] = None if fields.get("target") is None else tuple(fields["target"])
    return Scene(**fields)


def staged_to_dict(staged: StagedScene) -> dict:
    """JSON-ready: the layout, the props (each with its role) and the room."""
    props = [{"role": role, **asdict(prop)} for prop, role in zip(staged.spec.props, staged.roles, strict=True)]
    return {"layout": scene_to_dict(staged.scene), "props": props, "room": asdict(staged.spec.room)}


def staged_from_dict(data: dict) -> StagedScene:
    props, roles = [], []
    for entry in data["props"]:
        fields = dict(entry)
        roles.append(fields.pop("role"))
        fields["size"] = tuple(fields["size"])
        props.append(PropSpec(**fields))
    room = dict(data["room"])
    for key in ("floor_rgb1", "floor_rgb2", "wall_rgb"):
        room[key] = tuple(room[key])
    room["light_pos"] = tuple(tuple(p) for p in room["light_pos"])
    return StagedScene(scene_from_dict(data["layout"]), SceneSpec(props=tuple(props), room=RoomStyle(**room)),
                       tuple(roles))
