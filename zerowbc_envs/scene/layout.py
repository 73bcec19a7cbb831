"""A scene: props on a floor inside four walls, with lights, as data and as MuJoCo elements.

:class:`SceneSpec` is what a clip names (its props, and the room's look). :func:`add_scene` adds it
to any MjSpec (the robot's, for the tracking task); :func:`build_scene_model` compiles it alone,
with a free camera, for rendering the human's egocentric view. Prop bodies are named
``prop<i>_<kind>`` in the order of ``SceneSpec.props``.

A scene is data: :meth:`SceneSpec.to_json` / :meth:`SceneSpec.from_json` write and read it as
plain JSON (a motion clip stores it so), validated by the dataclasses on the way in.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from zerowbc_envs.scene.props import PropSpec, add_prop

FLOOR_TEXTURES: tuple[str, ...] = ("checker", "flat", "gradient")
ROOM_HALF_EXTENT = (6.0, 6.0)  # m, walls this far from the origin
WALL_HEIGHT = 2.8
EGO_CAMERA = "ego_camera"
MAX_SCENE_PROPS = 64  # a scene read from a file names at most this many props
MAX_SCENE_JSON_CHARS = 1_000_000


@dataclass(frozen=True)
class RoomStyle:
    """Floor and wall colours and texture, and the lights (randomized per sample by :meth:`sample`)."""

    floor_rgb1: tuple[float, float, float] = (0.25, 0.30, 0.35)
    floor_rgb2: tuple[float, float, float] = (0.18, 0.22, 0.26)
    floor_texture: str = "checker"
    floor_repeat: float = 8.0
    wall_rgb: tuple[float, float, float] = (0.75, 0.74, 0.70)
    walls: bool = True
    light_pos: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 2.6),)
    light_diffuse: float = 0.7
    ambient: float = 0.25

    def __post_init__(self) -> None:
        if self.floor_texture not in FLOOR_TEXTURES:
            raise ValueError(f"floor_texture must be one of {FLOOR_TEXTURES}, got {self.floor_texture!r}")
        colours = (*self.floor_rgb1, *self.floor_rgb2, *self.wall_rgb)
        if not all(0.0 <= c <= 1.0 for c in colours):
            raise ValueError("colours are RGB in [0, 1]")
        if not (0 < self.light_diffuse <= 1.5 and 0 <= self.ambient <= 1 and self.floor_repeat > 0):
            raise ValueError("light_diffuse must be in (0, 1.5], ambient in [0, 1], floor_repeat > 0")
        if not self.light_pos:
            raise ValueError("a room needs at least one light")

    @classmethod
    def sample(cls, rng: np.random.Generator) -> RoomStyle:
        base = rng.uniform(0.15, 0.75, 3)
        lights = tuple((float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)), float(rng.uniform(2.2, 2.7)))
                       for _ in range(int(rng.integers(1, 3))))  # software rendering pays per light
        return cls(floor_rgb1=tuple(base), floor_rgb2=tuple(np.clip(base * rng.uniform(0.6, 0.9), 0, 1)),
                   floor_texture=str(rng.choice(FLOOR_TEXTURES)), floor_repeat=float(rng.uniform(4, 16)),
                   wall_rgb=tuple(rng.uniform(0.35, 0.95, 3)), walls=bool(rng.random() < 0.8),
                   light_pos=lights, light_diffuse=float(rng.uniform(0.5, 0.9) / math.sqrt(len(lights))),
                   ambient=float(rng.uniform(0.15, 0.4)))


@dataclass(frozen=True)
class SceneSpec:
    """The props of one scene and the room they stand in."""

    props: tuple[PropSpec, ...] = ()
    room: RoomStyle = field(default_factory=RoomStyle)

    def __post_init__(self) -> None:
        object.__setattr__(self, "props", tuple(self.props))
        if not all(isinstance(p, PropSpec) for p in self.props):
            raise ValueError("SceneSpec.props must hold PropSpec objects")
        if len(self.props) > MAX_SCENE_PROPS:
            raise ValueError(f"a scene holds at most {MAX_SCENE_PROPS} props, got {len(self.props)}")
        if not isinstance(self.room, RoomStyle):
            raise ValueError(f"SceneSpec.room must be a RoomStyle, got {type(self.room).__name__}")

    def body_names(self) -> tuple[str, ...]:
        return tuple(prop_body_name(i, p.kind) for i, p in enumerate(self.props))

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        return {"props": [dataclasses.asdict(p) for p in self.props], "room": dataclasses.asdict(self.room)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)

    @classmethod
    def from_dict(cls, data: Any) -> SceneSpec:
        """Inverse of :meth:`to_dict`; ``ValueError`` with one line naming the first bad entry."""
        data = _checked_dict(data, "scene", ("props", "room"))
        props = data.get("props", [])
        if not isinstance(props, list):
            raise ValueError(f"scene: 'props' must be a list, got {type(props).__name__}")
        if len(props) > MAX_SCENE_PROPS:
            raise ValueError(f"scene: at most {MAX_SCENE_PROPS} props, got {len(props)}")
        specs = tuple(_from_fields(PropSpec, item, f"scene.props[{i}]") for i, item in enumerate(props))
        room = _from_fields(RoomStyle, data["room"], "scene.room") if "room" in data else RoomStyle()
        return cls(props=specs, room=room)

    @classmethod
    def from_json(cls, text: str) -> SceneSpec:
        if not isinstance(text, str) or len(text) > MAX_SCENE_JSON_CHARS:
            raise ValueError(f"scene JSON must be a string of at most {MAX_SCENE_JSON_CHARS} characters")
        try:
            data = json.loads(text, parse_constant=_reject_constant)
        except (json.JSONDecodeError, RecursionError) as error:
            raise ValueError(f"scene: not valid JSON ({error})") from None
        return cls.from_dict(data)


def _reject_constant(name: str) -> float:
    raise ValueError(f"scene: {name} is not a number a scene may hold")


def _checked_dict(data: Any, where: str, known: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; expected some of {sorted(known)}")
    return data


def _value(value: Any, like: Any, where: str) -> Any:
    """``value`` (from JSON) as the type of the field default ``like``: float, str, bool or tuple."""
    if isinstance(like, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(like, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if isinstance(like, str):
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    if not isinstance(value, list):
        raise ValueError(f"{where}: expected a list, got {value!r}")
    if like and isinstance(like[0], tuple):  # any number of fixed-length rows (light positions)
        return tuple(_value(v, like[0], f"{where}[{i}]") for i, v in enumerate(value))
    if len(value) != len(like):
        raise ValueError(f"{where}: expected {len(like)} numbers, got {value!r}")
    return tuple(_value(v, d, f"{where}[{i}]") for i, (v, d) in enumerate(zip(value, like)))


def _from_fields(cls, data: Any, where: str):
    """A ``cls`` dataclass (PropSpec, RoomStyle) from a JSON object; its ``__post_init__`` validates."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    data = _checked_dict(data, where, names)
    defaults = cls(kind="box") if cls is PropSpec else cls()
    if cls is PropSpec and "kind" not in data:
        raise ValueError(f"{where}: missing 'kind'")
    kwargs = {name: _value(value, getattr(defaults, name), f"{where}.{name}") for name, value in data.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as error:
        raise ValueError(f"{where}: {error}") from None


def prop_body_name(index: int, kind: str) -> str:
    return f"prop{index}_{kind}"


def add_room(spec: mujoco.MjSpec, room: RoomStyle, floor_name: str = "floor") -> None:
    """Floor texture and material (on the geom ``floor_name``, added when missing), walls and lights."""
    builtin = {"checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER, "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
               "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT}[room.floor_texture]
    texture = spec.add_texture(name="scene_floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=builtin,
                               width=256, height=256, rgb1=room.floor_rgb1, rgb2=room.floor_rgb2)
    material = spec.add_material(name="scene_floor_mat", texrepeat=(room.floor_repeat, room.floor_repeat),
                                 reflectance=0.0)  # a reflective floor renders the scene twice
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    floor = spec.geom(floor_name)
    if floor is None:
        floor = spec.worldbody.add_geom(name=floor_name, type=mujoco.mjtGeom.mjGEOM_PLANE, size=(0, 0, 0.05),
                                        condim=3, friction=(1.0, 0.005, 0.0001))
    floor.material = material.name
    if room.walls:
        hx, hy = ROOM_HALF_EXTENT
        for name, pos, half in (("north", (hx, 0), (0.05, hy)), ("south", (-hx, 0), (0.05, hy)),
                                ("east", (0, hy), (hx, 0.05)), ("west", (0, -hy), (hx, 0.05))):
            spec.worldbody.add_geom(name=f"wall_{name}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                    pos=(*pos, 0.5 * WALL_HEIGHT), size=(*half, 0.5 * WALL_HEIGHT),
                                    rgba=(*room.wall_rgb, 1.0), contype=0, conaffinity=0)
    for i, pos in enumerate(room.light_pos):
        # Directional, shining from ``pos`` towards the room's centre: no falloff to tune, and cheap.
        direction = -np.asarray(pos, dtype=float) / max(float(np.linalg.norm(pos)), 1e-9)
        spec.worldbody.add_light(name=f"scene_light{i}", pos=pos, dir=direction, castshadow=False,
                                 diffuse=(room.light_diffuse,) * 3, type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    spec.visual.headlight.ambient = (room.ambient,) * 3
    spec.visual.headlight.diffuse = (0.2,) * 3


def add_scene(spec: mujoco.MjSpec, scene: SceneSpec, with_room: bool = True) -> list[mujoco.MjsBody]:
    """Add the props (and, ``with_room``, the room) of ``scene`` to ``spec``; returns the prop bodies."""
    if with_room:
        add_room(spec, scene.room)
    return [add_prop(spec, prop, name) for prop, name in zip(scene.props, scene.body_names(), strict=True)]


def build_scene_model(scene: SceneSpec, size: tuple[int, int] = (480, 640)) -> mujoco.MjModel:
    """The scene alone (no robot) with a movable camera ``ego_camera`` (fovy 70, as the chest camera)."""
    spec = mujoco.MjSpec()
    spec.modelname = "zerowbc_scene"
    spec.visual.global_.offheight, spec.visual.global_.offwidth = size
    add_scene(spec, scene)
    spec.worldbody.add_camera(name=EGO_CAMERA, pos=(0, 0, 1.0), fovy=70.0)
    return spec.compile()


def look_quat(yaw: float, pitch: float) -> np.ndarray:
    """wxyz orientation of a MuJoCo camera facing heading ``yaw`` and tilted ``pitch`` rad down.

    A MuJoCo camera looks along its -z with +y up; the frame is built from that forward and up.
    """
    forward = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)])
    up = np.array([math.sin(pitch) * math.cos(yaw), math.sin(pitch) * math.sin(yaw), math.cos(pitch)])
    x = np.cross(forward, up)
    matrix = np.stack((x, up, -forward), axis=1)  # columns: camera x, y, z in world
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, matrix.reshape(-1))
    return quat
