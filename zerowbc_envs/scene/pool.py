"""A fixed pool of props compiled into one model, placed or parked per sub-environment at reset.

A vector environment compiles one model. Its pool holds, per prop kind, as many template bodies
as the busiest scene needs (:meth:`PropPool.from_scenes`); a reset gives each template the prop
its clip names, on that sub-environment's own ``MjModel`` copy, or parks it. Nothing recompiles.

- **Geometry.** Each distinct :class:`PropSpec` is compiled alone once (cached) and its geoms are
  copied into the template's geom slots of the same primitive type: size, pose in the body,
  ``geom_rbound`` and ``geom_aabb`` (MuJoCo's broadphase and its sphere/box filters read these,
  so a resized prop would otherwise collide at its old size), colour, friction and condim. Slots
  the prop does not use get an empty collision bitmask and no colour. The body's bounding-volume
  hierarchy (``bvh_aabb``, the midphase) is refitted to the new geoms.
- **Free props** (box, ball) also take the compiled mass, inertia and inertial frame; the caller
  runs ``mj_setConst`` afterwards (as for domain randomization).
- **Placement.** Static props are mocap bodies (``mocap_pos``/``mocap_quat``), free props set the
  ``qpos``/``qvel`` of their free joint.
- **Parking.** An unused template moves far outside any room and below the floor, spread apart,
  with zero collision bitmasks on its geoms and body (no pair with anything survives the
  broadphase; below the floor plane's half-space that matters); a parked free prop is
  gravity-compensated so that it stays where it was put.

Template bodies are named :func:`pool_body_name` (``pool_<kind><j>``), their geoms ``<body>/g<n>``.
"""

from __future__ import annotations

import copy
import functools
import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.scene.props import FREE_KINDS, PROP_KINDS, STYLES, PropSpec, add_prop

# Parked templates: this far out (m), spread 10 m apart, well below the floor.
PARK_ORIGIN = (500.0, 500.0, -50.0)
PARK_SPACING = 10.0
_UNUSED_HALF = 1e-3  # size of an unused geom slot (kept tiny so it does not widen the BVH)
_GEOM_TYPES = (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE)

# One valid prop of each kind (and style): templates get as many geoms of each type as the most
# demanding style of their kind builds.
_REPRESENTATIVE: dict[str, PropSpec] = {
    "box": PropSpec("box", size=(0.4, 0.4, 0.4)),
    "ball": PropSpec("ball", size=(0.22, 0.22, 0.22)),
    "sofa": PropSpec("sofa", size=(0.9, 1.8, 0.85), seat_height=0.42),
    "chair": PropSpec("chair", size=(0.5, 0.5, 0.9), seat_height=0.45, style="four_legs"),
    "obstacle": PropSpec("obstacle", size=(0.4, 0.4, 0.6), style="block"),
    "platform": PropSpec("platform", size=(1.0, 1.0, 0.2)),
    "marker": PropSpec("marker", size=(0.5, 0.5, 0.005)),
}


def pool_body_name(kind: str, index: int) -> str:
    return f"pool_{kind}{index}"


@dataclass(frozen=True)
class PropPool:
    """How many template bodies of each kind the model holds, in :data:`PROP_KINDS` order."""

    counts: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        counts = dict(self.counts.items() if isinstance(self.counts, Mapping) else self.counts)
        for kind, count in counts.items():
            if kind not in PROP_KINDS:
                raise ValueError(f"scene pool: unknown prop kind {kind!r}; expected one of {PROP_KINDS}")
            if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
                raise ValueError(f"scene pool: the count of {kind!r} must be a non-negative integer, got {count!r}")
        object.__setattr__(self, "counts", tuple((k, int(counts[k])) for k in PROP_KINDS if counts.get(k, 0) > 0))

    @classmethod
    def from_scenes(cls, scenes: Iterable[SceneSpec | None]) -> PropPool:
        """The most props of each kind that any one scene names."""
        most: Counter[str] = Counter()
        for scene in scenes:
            if scene is not None:
                most |= Counter(p.kind for p in scene.props)
        return cls(tuple(most.items()))

    @property
    def is_empty(self) -> bool:
        return not self.counts

    def count(self, kind: str) -> int:
        return dict(self.counts).get(kind, 0)

    @property
    def slots(self) -> tuple[tuple[str, int], ...]:
        """(kind, index within the kind) of every template body, in model order."""
        return tuple((kind, j) for kind, n in self.counts for j in range(n))

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(pool_body_name(kind, j) for kind, j in self.slots)

    def assign(self, scene: SceneSpec | None, where: str = "scene") -> list[int]:
        """The slot each prop of ``scene`` takes (the j-th prop of a kind takes that kind's j-th slot)."""
        if scene is None:
            return []
        slots = {slot: i for i, slot in enumerate(self.slots)}
        seen: Counter[str] = Counter()
        out = []
        for prop in scene.props:
            key = (prop.kind, seen[prop.kind])
            seen[prop.kind] += 1
            if key not in slots:
                raise ValueError(f"{where} names {sum(p.kind == prop.kind for p in scene.props)} {prop.kind!r} "
                                 f"props but the scene pool holds {self.count(prop.kind)}; raise the pool's count "
                                 f"(config.scene.pool) or leave it None to size it from the clips")
            out.append(slots[key])
        return out


    def slot_props(self, scene: SceneSpec | None, where: str = "scene") -> list[PropSpec | None]:
        """The prop of each slot, in slot order (None: the slot is parked)."""
        props: list[PropSpec | None] = [None] * len(self.slots)
        if scene is not None:
            for prop, slot in zip(scene.props, self.assign(scene, where), strict=True):
                props[slot] = prop
        return props


# ---------------------------------------------------------------- templates
@functools.cache
def _template_types(kind: str) -> tuple[tuple[int, int], ...]:
    """(geom type, count) of a kind's template: per type, the most that any style of the kind builds."""
    base = _REPRESENTATIVE[kind]
    most: Counter[int] = Counter()
    for style in STYLES.get(kind, (base.style,)):
        geometry = prop_geometry(PropSpec(**{**base.__dict__, "style": style}))
        most |= Counter(int(t) for t in geometry.type)
    return tuple((t, most[t]) for t in map(int, _GEOM_TYPES) if most[t])


def add_pool(spec: mujoco.MjSpec, pool: PropPool) -> list[mujoco.MjsBody]:
    """Add the template bodies of ``pool`` to ``spec`` (parked); returns them in slot order."""
    pristine = mujoco.MjSpec().default  # our geoms ignore the file's <default> classes
    bodies = []
    for s, (kind, j) in enumerate(pool.slots):
        name = pool_body_name(kind, j)
        body = spec.worldbody.add_body(name=name, pos=park_position(s))
        body.explicitinertial = True  # set per reset from the prop (free) or irrelevant (mocap)
        body.mass, body.inertia = 1.0, (0.01, 0.01, 0.01)
        body.ipos, body.iquat = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)  # unset, the compiler uses ``pos``
        if kind in FREE_KINDS:
            body.add_freejoint(name=f"{name}/free")
        else:
            body.mocap = True
        n = 0
        for geom_type, count in _template_types(kind):
            for _ in range(count):
                # Collidable at compile time, or the compiler leaves the geom out of the body's BVH.
                geom = body.add_geom(pristine, name=f"{name}/g{n}", type=mujoco.mjtGeom(geom_type),
                                     size=(0.05, 0.05, 0.05), pos=(0, 0, 0), mass=0.0)
                geom.condim = 3
                n += 1
        bodies.append(body)
    return bodies


def park_position(slot: int) -> np.ndarray:
    x, y, z = PARK_ORIGIN
    return np.array([x + PARK_SPACING * slot, y, z])


# ---------------------------------------------------------------- prop geometry
@dataclass(frozen=True)
class PropGeometry:
    """A prop's compiled geoms (in its body frame) and inertial properties."""

    type: np.ndarray  # (G,) mjtGeom
    size: np.ndarray  # (G, 3)
    pos: np.ndarray  # (G, 3)
    quat: np.ndarray  # (G, 4)
    rbound: np.ndarray  # (G,)
    aabb: np.ndarray  # (G, 6) centre and half sizes in the geom frame
    rgba: np.ndarray  # (G, 4)
    friction: np.ndarray  # (G, 3)
    condim: np.ndarray  # (G,)
    mass: float
    inertia: np.ndarray  # (3,)
    ipos: np.ndarray  # (3,)
    iquat: np.ndarray  # (4,)


@functools.lru_cache(maxsize=4096)
def prop_geometry(prop: PropSpec) -> PropGeometry:
    """``prop`` compiled alone (about 2 ms, once per distinct prop)."""
    spec = mujoco.MjSpec()
    add_prop(spec, prop, "prop")
    model = spec.compile()
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "prop")
    geoms = np.flatnonzero(model.geom_bodyid == body)
    return PropGeometry(
        type=model.geom_type[geoms].copy(), size=model.geom_size[geoms].copy(), pos=model.geom_pos[geoms].copy(),
        quat=model.geom_quat[geoms].copy(), rbound=model.geom_rbound[geoms].copy(),
        aabb=model.geom_aabb[geoms].copy(), rgba=model.geom_rgba[geoms].copy(),
        friction=model.geom_friction[geoms].copy(), condim=model.geom_condim[geoms].copy(),
        mass=float(model.body_mass[body]), inertia=model.body_inertia[body].copy(),
        ipos=model.body_ipos[body].copy(), iquat=model.body_iquat[body].copy(),
    )


# ---------------------------------------------------------------- a pool inside a compiled model
@dataclass(frozen=True)
class PoolSlot:
    kind: str
    body: int
    mocap: int  # -1 for free props
    qpos: int  # first qpos of the free joint, -1 for static props
    dof: int  # first dof of the free joint, -1 for static props
    geoms: dict[int, np.ndarray]  # geom type -> template geom ids of that type
    contype: int
    conaffinity: int


_GEOM_FIELDS = ("size", "pos", "quat", "rbound", "aabb", "rgba", "friction", "condim", "contype", "conaffinity")


@dataclass(frozen=True)
class _SlotPatch:
    """Values :meth:`PoolLayout.apply` writes for one prop in one slot."""

    geoms: np.ndarray  # the slot's geom ids
    body: int
    geom_values: dict[str, np.ndarray]  # geom field -> values over ``geoms``
    body_values: dict[str, object]  # body field -> value
    bvh: slice  # the body's BVH nodes
    bvh_aabb: np.ndarray | None


class PoolLayout:
    """Name-resolved ids of the pool's templates in a compiled model, and the per-reset writers."""

    def __init__(self, model: mujoco.MjModel, pool: PropPool) -> None:
        self.pool = pool
        self._scratch = copy.copy(model)  # where each (slot, prop) patch is worked out once
        self._patches: dict[tuple[int, PropSpec | None], _SlotPatch] = {}
        self.slots: list[PoolSlot] = []
        for kind, j in pool.slots:
            name = pool_body_name(kind, j)
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if body < 0:
                raise ValueError(f"model has no pool body {name!r}; build it with add_pool()")
            geoms = np.flatnonzero(model.geom_bodyid == body)
            free = kind in FREE_KINDS
            joint = model.body_jntadr[body]
            self.slots.append(PoolSlot(
                kind=kind, body=body, mocap=-1 if free else int(model.body_mocapid[body]),
                qpos=int(model.jnt_qposadr[joint]) if free else -1, dof=int(model.jnt_dofadr[joint]) if free else -1,
                geoms={int(t): geoms[model.geom_type[geoms] == t] for t in np.unique(model.geom_type[geoms])},
                contype=int(model.geom_contype[geoms[0]]), conaffinity=int(model.geom_conaffinity[geoms[0]]),
            ))

    @property
    def prop_geom_ids(self) -> np.ndarray:
        """Every template geom id (the geoms a robot can touch as props)."""
        return np.concatenate([ids for slot in self.slots for ids in slot.geoms.values()]) if self.slots \
            else np.zeros(0, dtype=np.int64)

    def apply(self, model: mujoco.MjModel, props: list[PropSpec | None]) -> None:
        """Give each slot of ``model`` (one environment's copy) the geometry of ``props[slot]``, or park it."""
        for s, prop in enumerate(props):
            patch = self._patch(s, prop)
            for field, value in patch.geom_values.items():
                getattr(model, f"geom_{field}")[patch.geoms] = value
            for field, value in patch.body_values.items():
                getattr(model, f"body_{field}")[patch.body] = value
            if patch.bvh_aabb is not None:
                model.bvh_aabb[patch.bvh] = patch.bvh_aabb

    def prepare(self, props: list[PropSpec | None]) -> None:
        """Work out (compile each new prop alone, refit the BVH) what :meth:`apply` will write, ahead of time."""
        for s, prop in enumerate(props):
            self._patch(s, prop)

    def _patch(self, s: int, prop: PropSpec | None) -> _SlotPatch:
        """What :meth:`apply` writes for ``prop`` in slot ``s``: worked out once on a scratch model, then cached."""
        key = (s, prop)
        if key not in self._patches:
            slot = self.slots[s]
            geoms = np.concatenate(list(slot.geoms.values()))
            if prop is None:
                # Geoms too: mj_setConst recomputes the body bitmask from them.
                zeros = np.zeros(len(geoms), dtype=np.int32)
                body = {"contype": 0, "conaffinity": 0, **({"gravcomp": 1.0} if slot.mocap < 0 else {})}
                self._patches[key] = _SlotPatch(geoms, slot.body, {"contype": zeros, "conaffinity": zeros}, body,
                                                slice(0), None)
            else:
                scratch = self._scratch
                self._write_geometry(scratch, slot, prop_geometry(prop), prop)
                refit_bvh(scratch, slot.body)
                adr, num = int(scratch.body_bvhadr[slot.body]), int(scratch.body_bvhnum[slot.body])
                body = {"contype": slot.contype, "conaffinity": slot.conaffinity}
                if slot.mocap < 0:  # a placed free prop falls under gravity with its own inertia
                    body.update(gravcomp=0.0, **{f: getattr(scratch, f"body_{f}")[slot.body].copy()
                                                 for f in ("mass", "inertia", "ipos", "iquat")})
                self._patches[key] = _SlotPatch(
                    geoms, slot.body, {f: getattr(scratch, f"geom_{f}")[geoms].copy() for f in _GEOM_FIELDS}, body,
                    slice(adr, adr + num), scratch.bvh_aabb[adr:adr + num].copy())
        return self._patches[key]

    @staticmethod
    def _write_geometry(model: mujoco.MjModel, slot: PoolSlot, geometry: PropGeometry, prop: PropSpec) -> None:
        for geom_type, ids in slot.geoms.items():
            source = np.flatnonzero(geometry.type == geom_type)
            if len(source) > len(ids):
                raise ValueError(f"{prop.kind} prop needs {len(source)} geoms of type {geom_type}, its pool template "
                                 f"has {len(ids)}")
            used, unused = ids[:len(source)], ids[len(source):]
            for field in ("size", "pos", "quat", "rbound", "aabb", "rgba", "friction", "condim"):
                getattr(model, f"geom_{field}")[used] = getattr(geometry, field)[source]
            model.geom_contype[used], model.geom_conaffinity[used] = slot.contype, slot.conaffinity
            model.geom_contype[unused] = model.geom_conaffinity[unused] = 0
            model.geom_rgba[unused] = 0.0
            model.geom_size[unused] = _UNUSED_HALF
            model.geom_pos[unused] = 0.0
            model.geom_quat[unused] = (1.0, 0.0, 0.0, 0.0)
            model.geom_aabb[unused] = (0.0, 0.0, 0.0, _UNUSED_HALF, _UNUSED_HALF, _UNUSED_HALF)
            model.geom_rbound[unused] = math.sqrt(3.0) * _UNUSED_HALF
        if slot.mocap < 0:
            model.body_mass[slot.body] = geometry.mass
            model.body_inertia[slot.body] = geometry.inertia
            model.body_ipos[slot.body] = geometry.ipos
            model.body_iquat[slot.body] = geometry.iquat

    def place(self, props: list[PropSpec | None], qpos: np.ndarray, qvel: np.ndarray, mocap_pos: np.ndarray,
              mocap_quat: np.ndarray) -> None:
        """Write the world pose of each slot's prop (at rest), or its parking place, into the state arrays."""
        for s, (slot, prop) in enumerate(zip(self.slots, props, strict=True)):
            pos = park_position(s) if prop is None else prop.body_pos()
            quat = np.array([1.0, 0.0, 0.0, 0.0]) if prop is None else prop.quat
            if slot.mocap >= 0:
                mocap_pos[slot.mocap], mocap_quat[slot.mocap] = pos, quat
            else:
                qpos[slot.qpos:slot.qpos + 3], qpos[slot.qpos + 3:slot.qpos + 7] = pos, quat
                qvel[slot.dof:slot.dof + 6] = 0.0


def refit_bvh(model: mujoco.MjModel, body: int) -> None:
    """Recompute the bounding boxes of ``body``'s BVH (inertial frame) from its current geoms.

    The tree's structure (which geoms share a node) stays as compiled; every node's box is made to
    enclose its leaves again, as MuJoCo's compiler builds it (``mjCBoundingVolumeHierarchy``).
    """
    adr, num = int(model.body_bvhadr[body]), int(model.body_bvhnum[body])
    if adr < 0 or num == 0:
        return
    ipos = model.body_ipos[body]
    inv = np.zeros(9)
    mujoco.mju_quat2Mat(inv, model.body_iquat[body])
    to_inertial = inv.reshape(3, 3).T
    signs = np.array([[(v >> k) & 1 for k in range(3)] for v in range(8)]) * 2.0 - 1.0
    child = model.bvh_child[adr:adr + num]
    nodeid = model.bvh_nodeid[adr:adr + num]

    def fit(node: int) -> np.ndarray:  # (6,) min, max
        if child[node, 0] < 0 and child[node, 1] < 0:
            g = int(nodeid[node])
            centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            corners = (centre + signs * half) @ rot.reshape(3, 3).T + model.geom_pos[g] - ipos
            corners = corners @ to_inertial.T
            aamm = np.concatenate((corners.min(axis=0), corners.max(axis=0)))
        else:
            boxes = [fit(int(c)) for c in child[node] if c >= 0]
            aamm = np.concatenate((np.min([b[:3] for b in boxes], axis=0), np.max([b[3:] for b in boxes], axis=0)))
        model.bvh_aabb[adr + node] = np.concatenate((0.5 * (aamm[:3] + aamm[3:]), 0.5 * (aamm[3:] - aamm[:3])))
        return aamm

    fit(0)
