"""A scene: props on a floor inside four walls, with lights, as data and as MuJoCo elements.

:class:`SceneSpec` is what a clip names (its props, and the room's look). :func:`add_scene` adds it
to any MjSpec (the robot's, for the tracking task); :func:`build_scene_model` compiles it alone,
with a free camera, for rendering the human's egocentric view. Prop bodies are named
``prop<i>_<kind>`` in the order of ``SceneSpec.props``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from zerowbc_envs.scene.props import PropSpec, add_prop

FLOOR_TEXTURES: tuple[str, ...] = ("checker", "flat", "gradient")
ROOM_HALF_EXTENT = (6.0, 6.0)  # m, walls this far from the origin
WALL_HEIGHT = 2.8
EGO_CAMERA = "ego_camera"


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

    def body_names(self) -> tuple[str, ...]:
        return tuple(prop_body_name(i, p.kind) for i, p in enumerate(self.props))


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
