"""Physical props built in code with MjSpec: boxes, sofas, chairs, a football, obstacles, platforms.

Every prop is one body named by the caller, with MuJoCo primitives only; its frame sits on the
floor at the footprint's centre, +x towards the prop's front (a seat's front is the side one sits
down from, away from the backrest). Sizes follow :class:`PropSpec`: (depth along the front, width
across it, height) in metres.

Static props (sofa, chairs, obstacles, platforms) are **mocap** bodies: the physics treats them as
fixed, and a vector environment moves them per sub-environment through ``data.mocap_pos`` /
``mocap_quat`` at reset, without recompiling. Boxes and the ball are free bodies (their pose lives in
``qpos``).

Numbers (documented here, used below):

- box: 0.30-0.45 m sides, 1-4 kg, uniform density, friction 0.8 (cardboard on hands and floor);
- sofa: seat 0.40-0.44 m high with a 0.20 m deep backrest and two arms 0.18 m wide, 0.20 m
  above the seat;
- chairs: seat 0.43-0.47 m high, backrest 0.06 m deep; styles :data:`CHAIR_STYLES`;
- football: size 5, radius 0.11 m, 0.43 kg, a thin shell (inertia 2/3 m r^2); rolling friction
  small so that a kicked ball rolls for metres;
- obstacles: :data:`OBSTACLE_SHAPES`;
- platform: a step or stage to stand on (any height; 0.1-0.4 m in the dataset);
- marker: a coloured patch on the floor (a goal or a drop-off spot), seen but not felt: it has no
  collision, so a robot walks over it as over the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.utils.rotations import yaw_quat

PROP_KINDS: tuple[str, ...] = ("box", "sofa", "chair", "ball", "obstacle", "platform", "marker")
FREE_KINDS: tuple[str, ...] = ("box", "ball")
CHAIR_STYLES: tuple[str, ...] = ("four_legs", "pedestal", "armchair", "sled")
OBSTACLE_SHAPES: tuple[str, ...] = ("block", "cylinder", "pillar", "barrier", "cone")
STYLES: dict[str, tuple[str, ...]] = {"chair": CHAIR_STYLES, "obstacle": OBSTACLE_SHAPES}

BOX_SIDES = (0.30, 0.45)
BOX_MASS = (1.0, 4.0)
BALL_RADIUS = 0.11
BALL_MASS = 0.43
SOFA_BACKREST_DEPTH = 0.20
SOFA_ARM_WIDTH = 0.18
SOFA_ARM_ABOVE_SEAT = 0.20
CHAIR_BACKREST_DEPTH = 0.06
_SEAT_THICKNESS = 0.08
_LEG_RADIUS = 0.025
_BOX_FRICTION = (0.8, 0.01, 0.001)
_BALL_FRICTION = (0.6, 0.005, 0.0002)  # sliding, torsional, rolling
_PROP_FRICTION = (1.0, 0.005, 0.0001)

# Colour words (the dataset's instructions name them) and their RGBA.
COLOR_RGBA: dict[str, tuple[float, float, float, float]] = {
    "red": (0.80, 0.12, 0.10, 1), "blue": (0.12, 0.25, 0.75, 1), "green": (0.15, 0.60, 0.20, 1),
    "yellow": (0.92, 0.80, 0.10, 1), "orange": (0.95, 0.50, 0.08, 1), "white": (0.92, 0.92, 0.90, 1),
    "black": (0.08, 0.08, 0.09, 1), "grey": (0.50, 0.50, 0.52, 1), "brown": (0.45, 0.28, 0.14, 1),
    "purple": (0.50, 0.20, 0.60, 1),
}


@dataclass(frozen=True)
class PropSpec:
    """One prop: kind, planar pose, size, and its look.

    ``size``: (depth, width, height) in metres; a ball's is its diameter thrice. ``seat_height``:
    seat surface height of a sofa or chair (its ``height`` is the backrest top). ``style``: a chair
    style or obstacle shape. ``mass``: kg, free props only (0: the kind's default). ``color``: a
    :data:`COLOR_RGBA` word.
    """

    kind: str
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    size: tuple[float, float, float] = (0.4, 0.4, 0.4)
    seat_height: float = 0.0
    style: str = ""
    mass: float = 0.0
    color: str = "grey"

    def __post_init__(self) -> None:
        if self.kind not in PROP_KINDS:
            raise ValueError(f"unknown prop kind {self.kind!r}; expected one of {PROP_KINDS}")
        if len(self.size) != 3 or not all(math.isfinite(s) and s > 0 for s in self.size):
            raise ValueError(f"{self.kind}: size must be three positive numbers (depth, width, height), got {self.size}")
        if not all(math.isfinite(v) for v in (self.x, self.y, self.yaw)):
            raise ValueError(f"{self.kind}: pose must be finite, got {(self.x, self.y, self.yaw)}")
        if self.kind in STYLES and self.style not in STYLES[self.kind]:
            raise ValueError(f"{self.kind} style must be one of {STYLES[self.kind]}, got {self.style!r}")
        if self.kind in ("sofa", "chair") and not 0.2 < self.seat_height < self.size[2]:
            raise ValueError(f"{self.kind}: seat_height must lie between 0.2 m and the height {self.size[2]}, "
                             f"got {self.seat_height}")
        if not (math.isfinite(self.mass) and self.mass >= 0) or (self.mass and self.kind not in FREE_KINDS):
            raise ValueError(f"{self.kind}: mass must be >= 0 and only set for {FREE_KINDS}, got {self.mass}")
        if self.color not in COLOR_RGBA:
            raise ValueError(f"unknown colour {self.color!r}; expected one of {sorted(COLOR_RGBA)}")

    @property
    def is_free(self) -> bool:
        return self.kind in FREE_KINDS

    @property
    def quat(self) -> np.ndarray:
        """wxyz yaw rotation of the prop frame."""
        return yaw_quat(self.yaw)

    def body_pos(self) -> np.ndarray:
        """World position of the body frame (free bodies: their centre; static: the floor point)."""
        z = {"box": 0.5 * self.size[2], "ball": 0.5 * self.size[0]}.get(self.kind, 0.0)
        return np.array([self.x, self.y, z])

    def default_mass(self) -> float:
        if self.kind == "ball":
            return BALL_MASS
        if self.kind == "box":
            return self.mass or 2.0
        return 0.0


def add_prop(spec: mujoco.MjSpec, prop: PropSpec, name: str) -> mujoco.MjsBody:
    """Add ``prop`` to ``spec``'s world as body ``name`` (geoms ``name/<part>``) and return the body."""
    pristine = mujoco.MjSpec().default  # our geoms ignore the file's <default> classes
    body = spec.worldbody.add_body(name=name, pos=prop.body_pos(), quat=prop.quat)
    rgba = COLOR_RGBA[prop.color]
    if prop.is_free:
        body.add_freejoint(name=f"{name}/free")
        _add_free_geoms(body, prop, name, rgba, pristine)
    else:
        body.mocap = True
        BUILDERS[prop.kind](body, prop, name, rgba, pristine)
    return body


def _geom(body: mujoco.MjsBody, default, name: str, kind: mujoco.mjtGeom, size, pos=(0, 0, 0), rgba=None,
          friction=_PROP_FRICTION, **kwargs) -> mujoco.MjsGeom:
    geom = body.add_geom(default, name=name, type=kind, size=(*size, *(0,) * (3 - len(size))), pos=pos,
                         rgba=rgba, friction=friction, **kwargs)
    geom.condim = 3
    return geom


def _add_free_geoms(body, prop: PropSpec, name: str, rgba, default) -> None:
    if prop.kind == "box":
        half = 0.5 * np.asarray(prop.size)
        _geom(body, default, f"{name}/box", mujoco.mjtGeom.mjGEOM_BOX, half, rgba=rgba, friction=_BOX_FRICTION,
              mass=prop.default_mass())
        return
    radius = 0.5 * prop.size[0]
    geom = _geom(body, default, f"{name}/ball", mujoco.mjtGeom.mjGEOM_SPHERE, (radius,), rgba=rgba,
                 friction=_BALL_FRICTION, mass=prop.default_mass())
    geom.condim = 6  # rolling friction acts
    # A football is a thin shell: I = 2/3 m r^2, not a solid sphere's 2/5.
    body.explicitinertial = True
    body.ipos, body.iquat = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)  # unset, the compiler puts the centre of mass at ``pos``
    body.mass = prop.default_mass()
    body.inertia = np.full(3, 2.0 / 3.0 * prop.default_mass() * radius**2)
    geom.mass = 0.0
    geom.density = 0.0


def _box(body, default, name: str, centre, half, rgba) -> None:
    _geom(body, default, name, mujoco.mjtGeom.mjGEOM_BOX, half, pos=centre, rgba=rgba)


def _cylinder(body, default, name: str, centre, radius: float, half_height: float, rgba) -> None:
    _geom(body, default, name, mujoco.mjtGeom.mjGEOM_CYLINDER, (radius, half_height), pos=centre, rgba=rgba)


def _sofa(body, prop: PropSpec, name: str, rgba, default) -> None:
    depth, width, height = prop.size
    seat = prop.seat_height
    back = min(SOFA_BACKREST_DEPTH, 0.5 * depth)
    # Seat cushion block from the floor to the seat surface, in front of the backrest.
    _box(body, default, f"{name}/seat", (0.5 * back, 0, 0.5 * seat), (0.5 * (depth - back), 0.5 * width, 0.5 * seat),
         rgba)
    _box(body, default, f"{name}/backrest", (-0.5 * depth + 0.5 * back, 0, 0.5 * height),
         (0.5 * back, 0.5 * width, 0.5 * height), rgba)
    arm = min(SOFA_ARM_WIDTH, 0.2 * width)
    arm_top = min(seat + SOFA_ARM_ABOVE_SEAT, height)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        _box(body, default, f"{name}/arm_{side}", (0, sign * (0.5 * width - 0.5 * arm), 0.5 * arm_top),
             (0.5 * depth, 0.5 * arm, 0.5 * arm_top), rgba)


def _chair(body, prop: PropSpec, name: str, rgba, default) -> None:
    depth, width, height = prop.size
    seat, t = prop.seat_height, _SEAT_THICKNESS
    back = CHAIR_BACKREST_DEPTH
    seat_depth = depth - back
    dark = tuple(0.6 * c for c in rgba[:3]) + (1.0,)
    _box(body, default, f"{name}/seat", (0.5 * back, 0, seat - 0.5 * t), (0.5 * seat_depth, 0.5 * width, 0.5 * t),
         rgba)
    _box(body, default, f"{name}/backrest", (-0.5 * depth + 0.5 * back, 0, 0.5 * (seat + height)),
         (0.5 * back, 0.5 * width, 0.5 * (height - seat)), rgba)
    leg_top = seat - t
    if prop.style in ("four_legs", "armchair"):
        for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            x = sx * (0.5 * depth - _LEG_RADIUS)
            _cylinder(body, default, f"{name}/leg{i}", (x, sy * (0.5 * width - _LEG_RADIUS), 0.5 * leg_top),
                      _LEG_RADIUS, 0.5 * leg_top, dark)
    elif prop.style == "pedestal":
        _cylinder(body, default, f"{name}/column", (0.5 * back, 0, 0.5 * leg_top), 0.04, 0.5 * leg_top, dark)
        _cylinder(body, default, f"{name}/foot", (0.5 * back, 0, 0.015), 0.5 * min(seat_depth, width), 0.015, dark)
    else:  # sled: two floor runners and two uprights per side
        for side, sign in (("left", 1.0), ("right", -1.0)):
            y = sign * (0.5 * width - 0.02)
            _box(body, default, f"{name}/runner_{side}", (0, y, 0.015), (0.5 * depth, 0.02, 0.015), dark)
            _box(body, default, f"{name}/upright_{side}", (0.5 * back, y, 0.5 * leg_top),
                 (0.02, 0.02, 0.5 * leg_top), dark)
    if prop.style == "armchair":
        for side, sign in (("left", 1.0), ("right", -1.0)):
            _box(body, default, f"{name}/arm_{side}", (0.5 * back, sign * (0.5 * width - 0.03), seat + 0.12),
                 (0.5 * seat_depth, 0.03, 0.02), dark)


def _obstacle(body, prop: PropSpec, name: str, rgba, default) -> None:
    depth, width, height = prop.size
    if prop.style in ("block", "barrier"):
        _box(body, default, f"{name}/{prop.style}", (0, 0, 0.5 * height), (0.5 * depth, 0.5 * width, 0.5 * height),
             rgba)
    elif prop.style in ("cylinder", "pillar"):
        _cylinder(body, default, f"{name}/{prop.style}", (0, 0, 0.5 * height), 0.5 * min(depth, width),
                  0.5 * height, rgba)
    else:  # cone: stacked cylinders narrowing upwards, on a square base
        _box(body, default, f"{name}/base", (0, 0, 0.015), (0.5 * depth, 0.5 * width, 0.015), rgba)
        tiers = 4
        for k in range(tiers):
            radius = 0.5 * min(depth, width) * (1.0 - (k + 0.5) / (tiers + 0.5))
            h = (height - 0.03) / tiers
            _cylinder(body, default, f"{name}/tier{k}", (0, 0, 0.03 + (k + 0.5) * h), radius, 0.5 * h, rgba)


def _platform(body, prop: PropSpec, name: str, rgba, default) -> None:
    depth, width, height = prop.size
    _box(body, default, f"{name}/top", (0, 0, 0.5 * height), (0.5 * depth, 0.5 * width, 0.5 * height), rgba)


def _marker(body, prop: PropSpec, name: str, rgba, default) -> None:
    depth, width, height = prop.size
    geom = _geom(body, default, f"{name}/patch", mujoco.mjtGeom.mjGEOM_BOX, (0.5 * depth, 0.5 * width, 0.5 * height),
                 pos=(0, 0, 0.5 * height), rgba=rgba)
    geom.contype = geom.conaffinity = 0


BUILDERS = {"sofa": _sofa, "chair": _chair, "obstacle": _obstacle, "platform": _platform, "marker": _marker}


def prop_geom_ids(model: mujoco.MjModel, body_name: str) -> np.ndarray:
    """Geom ids of a prop body (for segmentation masks and contact filters)."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    if body < 0:
        raise KeyError(f"model has no prop body {body_name!r}")
    return np.flatnonzero(model.geom_bodyid == body)
