"""Scenes in the tracking task: the prop pool in the robot's model, placed per reset, and the prop
contacts that belong to the task.

One model is compiled per environment object: the G1 plus a :class:`~zerowbc_envs.scene.pool.PropPool`
sized from the motion library (or ``config.scene.pool``). With no scene in the library the pool is
empty and the model is exactly the empty-floor G1. At reset each sub-environment's own model copy
takes the props its clip names (:class:`~zerowbc_envs.scene.pool.PoolLayout`), the rest are parked.

**Prop contacts.** The undesired-contacts penalty reads each robot body's net contact force (one
MuJoCo contact sensor per body, against everything). For every pool body of a kind listed in
``config.scene.allowed_contacts`` and every listed robot body, a second contact sensor measures
the force between just that robot body and that prop (``<pool body>/<robot body>_touch``). The
kernel subtracts these from the net force before it applies the threshold, so the pelvis on a
seat is allowed while the same pelvis on the floor still counts. A parked prop touches nothing and
contributes zero, which makes the allowance follow each sub-environment's scene without masks.
Both sensors report the force on the robot body in the world frame, so the difference is the
force from everything else.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence

import mujoco
import numpy as np

from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.robots import g1
from zerowbc_envs.scene.layout import SceneSpec, add_scene
from zerowbc_envs.scene.pool import PoolLayout, PropPool, add_pool, prop_geometry
from zerowbc_envs.scene.props import PropSpec
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig

logger = logging.getLogger(__name__)

# Free props outside these bounds make the 5 ms step unstable (too light against the robot's
# 35 kg, or too thin for the contact solver to catch within a step).
FREE_PROP_MASS = (0.05, 50.0)  # kg
FREE_PROP_MIN_SIZE = 0.04  # m, smallest extent
# Free props that interpenetrate another prop at rest by more than this are refused.
OVERLAP_TOLERANCE = 0.005  # m


def prop_contact_sensor_name(pool_body: str, robot_body: str) -> str:
    return f"{pool_body}/{robot_body}_touch"


class TaskScenes:
    """The compiled task model with its prop pool, and which prop each clip puts in each slot."""

    def __init__(self, config: TrackingEnvConfig, clips: Sequence[MotionClip]) -> None:
        cfg = config.scene
        scenes = [clip.scene if cfg.enabled else None for clip in clips]
        self.pool = PropPool(cfg.pool) if cfg.pool is not None else PropPool.from_scenes(scenes)
        # Per clip: the prop of each pool slot (None: parked); clips with equal scenes share a key.
        self.clip_props: list[list[PropSpec | None]] = []
        keys: dict[tuple, int] = {}
        self.clip_key = np.zeros(len(clips), dtype=np.int64)
        for c, (clip, scene) in enumerate(zip(clips, scenes, strict=True)):
            props = self._slot_props(scene, f"clip {clip.name!r}'s scene")
            self.clip_props.append(props)
            self.clip_key[c] = keys.setdefault(tuple(props), len(keys))
        spec = g1.build_g1_spec(config.robot_mjcf)
        if not self.pool.is_empty:
            # The parked props lie hundreds of metres away; left to the compiler, the model's extent
            # would grow with them, and the renderer's near clip (0.01 x extent) would hide the robot.
            spec.stat.extent, spec.stat.center = _robot_statistic(config.robot_mjcf)
        add_pool(spec, self.pool)
        self.sensor_pairs = _add_prop_contact_sensors(spec, self.pool, dict(cfg.allowed_contacts))
        self.model = spec.compile()
        self.layout = PoolLayout(self.model, self.pool) if self.active else None
        if self.layout is not None:  # every prop compiled here, none at reset
            for c in np.unique(self.clip_key, return_index=True)[1]:
                self.layout.prepare(self.clip_props[c])

    @property
    def active(self) -> bool:
        return not self.pool.is_empty

    def _slot_props(self, scene: SceneSpec | None, where: str) -> list[PropSpec | None]:
        props = self.pool.slot_props(scene, where)
        if scene is not None:
            check_scene(scene, where)
        return props

    def prop_contact_pairs(self, indices: g1.G1Indices, state_offset: int) -> np.ndarray:
        """(P, 2) int64: row of ``indices.contact_force`` and first column of the prop sensor in the state row."""
        rows = []
        for pool_body, robot_body in self.sensor_pairs:
            sensor = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR,
                                       prop_contact_sensor_name(pool_body, robot_body))
            rows.append((indices.contact_body_names.index(robot_body), state_offset + self.model.sensor_adr[sensor]))
        return np.array(rows, dtype=np.int64).reshape(-1, 2)

    def apply(self, model: mujoco.MjModel, clip: int) -> None:
        """Give ``model`` (one environment's copy) the props of ``clip``; the caller runs mj_setConst."""
        if self.layout is not None:
            self.layout.apply(model, self.clip_props[clip])

    def place(self, clip: int, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Write the free props' poses into ``qpos``/``qvel``; returns (mocap_pos, mocap_quat), or None."""
        if self.layout is None:
            return None
        mocap_pos, mocap_quat = np.zeros((self.model.nmocap, 3)), np.zeros((self.model.nmocap, 4))
        self.layout.place(self.clip_props[clip], qpos, qvel, mocap_pos, mocap_quat)
        return mocap_pos, mocap_quat


@functools.lru_cache(maxsize=8)
def _robot_statistic(robot_mjcf: str | None) -> tuple[float, np.ndarray]:
    """The robot model's own extent and centre (what the compiler finds without props)."""
    model = g1.build_g1_spec(robot_mjcf).compile()
    return float(model.stat.extent), model.stat.center.copy()


def _add_prop_contact_sensors(spec: mujoco.MjSpec, pool: PropPool,
                              allowed: dict[str, tuple[str, ...]]) -> list[tuple[str, str]]:
    """One contact sensor per (pool body, allowed robot body) pair; returns the pairs in sensor order."""
    robot_bodies = set(g1.robot_body_names(spec))
    pairs = []
    for (kind, _), pool_body in zip(pool.slots, pool.body_names, strict=True):
        for body in allowed.get(kind, ()):
            if body not in robot_bodies:
                raise ValueError(f"config.scene.allowed_contacts[{kind!r}] names {body!r}, which is not a body of "
                                 f"the robot; its bodies: {sorted(robot_bodies)}")
            # Always-allowed bodies need no sensor, nor do bodies that cannot touch anything.
            if body in g1.CONTACT_ALLOWED_BODIES or not _collides(spec.body(body)):
                continue
            spec.add_sensor(name=prop_contact_sensor_name(pool_body, body), type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=mujoco.mjtObj.mjOBJ_BODY, objname=body, reftype=mujoco.mjtObj.mjOBJ_BODY,
                            refname=pool_body, intprm=[2, 3, 1])  # force, net force, one slot (as the robot's)
            pairs.append((pool_body, body))
    return pairs


def _collides(body: mujoco.MjsBody) -> bool:
    return any(geom.contype or geom.conaffinity for geom in body.geoms)


def check_scene(scene: SceneSpec, where: str = "scene") -> None:
    """Refuse props that would make the physics unstable: free props too light, heavy or thin, or
    a free prop interpenetrating another prop at rest (e.g. a box placed inside a platform)."""
    for i, prop in enumerate(scene.props):
        if not prop.is_free:
            continue
        geometry = prop_geometry(prop)
        if not FREE_PROP_MASS[0] <= geometry.mass <= FREE_PROP_MASS[1]:
            raise ValueError(f"{where}: prop {i} ({prop.kind}) weighs {geometry.mass:g} kg; free props must weigh "
                             f"{FREE_PROP_MASS[0]:g}-{FREE_PROP_MASS[1]:g} kg for a stable 5 ms step")
        if min(prop.size) < FREE_PROP_MIN_SIZE:
            raise ValueError(f"{where}: prop {i} ({prop.kind}) is {min(prop.size):g} m thin; free props must be at "
                             f"least {FREE_PROP_MIN_SIZE:g} m in every direction for a stable 5 ms step")
    overlap = _worst_overlap(SceneSpec(props=scene.props)) if any(p.is_free for p in scene.props) else None
    if overlap is not None:
        i, j, depth = overlap
        raise ValueError(f"{where}: props {i} ({scene.props[i].kind}) and {j} ({scene.props[j].kind}) overlap by "
                         f"{100 * depth:.1f} cm; move them apart (props stand on the floor)")


@functools.lru_cache(maxsize=1024)
def _worst_overlap(scene: SceneSpec) -> tuple[int, int, float] | None:
    """(prop i, prop j, depth in m) of the deepest interpenetration between props at rest, if any."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(0, 0, 0.05))
    add_scene(spec, scene, with_room=False)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    names = scene.body_names()
    worst = None
    for contact in data.contact[:data.ncon]:
        bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) for g in contact.geom]
        if contact.dist < -OVERLAP_TOLERANCE and all(b in names for b in bodies):
            if worst is None or -contact.dist > worst[2]:
                i, j = sorted(names.index(b) for b in bodies)
                worst = (i, j, float(-contact.dist))
    return worst
