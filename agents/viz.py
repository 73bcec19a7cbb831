"""Rendering for videos and the viewer: the reference as a translucent ghost robot, labelled targets.

Frames of ``zerowbc demo``, ``zerowbc evaluate --videos`` and ``zerowbc play`` show

- the simulated robot as it is;
- the reference pose as a **ghost**: a second copy of the robot's geoms drawn from the reference
  qpos, green and translucent (alpha :data:`GHOST_ALPHA`), over the simulated robot, so that any
  tracking error shows as the two copies drifting apart;
- the five **interaction targets** of the current reference frame (g_inter positions) as labelled
  spheres, colour-coded (:data:`TARGET_STYLES`): root (pelvis) yellow, left wrist red, right wrist
  blue, left foot magenta, right foot cyan.

Cameras (:data:`CAMERAS`): ``tracking``, the model's side camera that follows the robot's centre of
mass, and ``front34``, a free camera looking at the pelvis from the front-left and above, following
it (its direction is fixed from the robot's heading at the episode's first frame, so the view does
not spin when the robot turns). Any other camera of the model (``chest_camera``) is accepted too.

The ghost needs no recompiled model: a copy of the ``MjModel`` (``copy.copy``) moves every geom that
is not the robot's into a hidden geom group, and ``mjv_addGeoms`` adds that copy's geoms, posed
by a second ``MjData``, to the scene, with their colour and alpha replaced.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.robots import g1
from zerowbc_envs.robots.g1 import G1Indices

GHOST_ALPHA = 0.3
GHOST_RGB = (0.3, 0.9, 0.45)
HIDDEN_GROUP = mujoco.mjNGROUP - 1  # the ghost model's non-robot geoms go here; the ghost option hides it
TARGET_RADIUS = 0.04
CAMERAS: tuple[str, ...] = (g1.TRACKING_CAMERA, "front34")


@dataclass(frozen=True)
class TargetStyle:
    label: str
    rgba: tuple[float, float, float, float]


# One style per interaction key (g1.INTERACTION_KEYS order: the rows of g_inter's positions).
TARGET_STYLES: dict[str, TargetStyle] = {
    "root": TargetStyle("root", (1.0, 0.85, 0.1, 0.9)),
    "left_wrist": TargetStyle("L wrist", (0.95, 0.15, 0.15, 0.9)),
    "right_wrist": TargetStyle("R wrist", (0.15, 0.35, 1.0, 0.9)),
    "left_foot": TargetStyle("L foot", (0.95, 0.2, 0.85, 0.9)),
    "right_foot": TargetStyle("R foot", (0.1, 0.85, 0.9, 0.9)),
}


def robot_geom_mask(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom,) bool: geoms of the robot, i.e. of bodies in the floating base's subtree (not props or floor)."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    if root < 0:
        raise ValueError(f"the model has no body {g1.ROOT_BODY!r}")
    return model.body_rootid[model.geom_bodyid] == root


def add_targets(scene: mujoco.MjvScene, positions: np.ndarray, labels: bool = True) -> None:
    """The interaction targets (5, 3), in g1.INTERACTION_KEYS order, as coloured (labelled) spheres."""
    for key, pos in zip(g1.INTERACTION_KEYS, np.asarray(positions, dtype=np.float64)):
        if scene.ngeom >= scene.maxgeom:
            return
        style = TARGET_STYLES[key]
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=np.array([TARGET_RADIUS, 0.0, 0.0]),
                            pos=pos, mat=np.eye(3).reshape(-1), rgba=np.array(style.rgba, dtype=np.float32))
        geom.label = style.label if labels else ""
        scene.ngeom += 1


class Ghost:
    """A translucent copy of the robot, posed from a reference qpos, added to any ``MjvScene``."""

    def __init__(self, model: mujoco.MjModel, alpha: float = GHOST_ALPHA,
                 rgb: tuple[float, float, float] = GHOST_RGB) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"ghost alpha must be in (0, 1], got {alpha}")
        self.model = copy.copy(model)  # MjModel's copy is a deep copy: the caller's model is untouched
        self.model.geom_group[~robot_geom_mask(model)] = HIDDEN_GROUP
        self.data = mujoco.MjData(self.model)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[HIDDEN_GROUP] = 0
        self._perturb = mujoco.MjvPerturb()
        self.rgba = np.array([*rgb, alpha], dtype=np.float32)

    def add(self, scene: mujoco.MjvScene, qpos: np.ndarray) -> None:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        first = scene.ngeom
        mujoco.mjv_addGeoms(self.model, self.data, self.option, self._perturb, mujoco.mjtCatBit.mjCAT_DYNAMIC,
                            scene)
        for i in range(first, scene.ngeom):
            geom = scene.geoms[i]
            geom.rgba[:] = self.rgba
            geom.matid = -1  # a material's colour would override the ghost's
            geom.transparent = int(self.rgba[3] < 1.0)  # decided by mjv_addGeoms from the old alpha


class Front34Camera:
    """A free camera on the pelvis from the front-left, above it: fixed direction, following position."""

    def __init__(self, distance: float = 3.2, elevation_deg: float = -18.0, side_deg: float = 45.0) -> None:
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = distance
        self.camera.elevation = elevation_deg
        self.side_deg = side_deg
        self.heading: float | None = None

    def update(self, pelvis_pos: np.ndarray, pelvis_quat: np.ndarray) -> mujoco.MjvCamera:
        if self.heading is None:
            w, x, y, z = pelvis_quat
            self.heading = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        # MuJoCo puts a free camera at lookat - distance * forward(azimuth): to stand at heading + side
        # (front-left of the robot) it must look the opposite way.
        self.camera.azimuth = math.degrees(self.heading) + self.side_deg + 180.0
        self.camera.lookat[:] = pelvis_pos
        return self.camera


class FrameRenderer:
    """Offscreen RGB frames of a model's data, with an optional reference ghost and labelled targets."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, camera: str = g1.TRACKING_CAMERA,
                 ghost_alpha: float = GHOST_ALPHA, labels: bool = True) -> None:
        self.model = model
        if camera != "front34" and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            cameras = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(f"unknown camera {camera!r}; choose 'front34' or one of the model's {cameras}")
        self.camera_name = camera
        self.labels = labels
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._ghost = Ghost(model, ghost_alpha)
        self._root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
        self.reset_view()

    def reset_view(self) -> None:
        """A new episode: ``front34`` takes its direction from the robot's heading at the next frame."""
        self._front34 = Front34Camera()

    @property
    def scene(self) -> mujoco.MjvScene:
        """The scene of the last frame (its cameras, geoms)."""
        return self._renderer.scene

    def camera(self, data: mujoco.MjData) -> mujoco.MjvCamera:
        if self.camera_name == "front34":
            return self._front34.update(data.xpos[self._root], data.xquat[self._root])
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        camera.fixedcamid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, self.camera_name)
        return camera

    def render(self, data: mujoco.MjData, ghost_qpos: np.ndarray | None = None, targets: np.ndarray | None = None,
               model: mujoco.MjModel | None = None) -> np.ndarray:
        """RGB (H, W, 3) uint8 of ``data``; ``model``: the model of ``data`` when it is a copy of the
        renderer's (a sub-environment's own, with randomized or resized props)."""
        scene = self._renderer.scene
        mujoco.mjv_updateScene(model or self.model, data, self._option, self._perturb, self.camera(data),
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        decorate(scene, self._ghost, ghost_qpos, targets, self.labels)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()


def decorate(scene: mujoco.MjvScene, ghost: Ghost, ghost_qpos: np.ndarray | None, targets: np.ndarray | None,
             labels: bool = True) -> None:
    """Add the ghost (when ``ghost_qpos`` is given) and the targets (when given) to ``scene``."""
    if ghost_qpos is not None:
        ghost.add(scene, ghost_qpos)
    if targets is not None:
        add_targets(scene, targets, labels)


def reference_qpos(qpos: np.ndarray, indices: G1Indices, root_pos: np.ndarray, root_quat: np.ndarray,
                   joint_pos: np.ndarray) -> np.ndarray:
    """A copy of ``qpos`` (props kept) with the robot's floating base and joints set to a reference pose."""
    out = np.array(qpos, dtype=np.float64)
    out[indices.root_qpos] = np.concatenate((root_pos, root_quat))
    out[indices.joint_qpos] = joint_pos
    return out


def reference_frame(env) -> tuple[np.ndarray, np.ndarray]:
    """The reference qpos of a tracking env's current frame (props as simulated) and its interaction
    targets (5, 3), world frame."""
    base = env.unwrapped
    core = base.core
    frames = core.bank.frames(core.bank.global_index(core.clip, core.frame))
    qpos = reference_qpos(base.data.qpos, core.indices, frames.root_pos[0], frames.root_quat[0], frames.joint_pos[0])
    return qpos, frames.inter_pos_w[0]


class EpisodeRenderer:
    """Frames of a tracking env's current state: the simulated robot, the reference ghost, the targets.

    Called once per frame (``renderer()``), e.g. after each ``reset`` and ``step``.
    """

    def __init__(self, env, camera: str | None = None, size: tuple[int, int] | None = None, ghost: bool = True,
                 ghost_alpha: float = GHOST_ALPHA, labels: bool = True) -> None:
        self.env = env.unwrapped
        height, width = size or self.env.config.render_size
        self.ghost = ghost
        self.renderer = FrameRenderer(self.env.model, height, width, camera or self.env.config.render_camera,
                                      ghost_alpha, labels)

    def __call__(self) -> np.ndarray:
        if self.env.core.step_count[0] == 0:
            self.renderer.reset_view()
        qpos, targets = reference_frame(self.env)
        return self.renderer.render(self.env.data, qpos if self.ghost else None, targets, model=self.env.model)

    def close(self) -> None:
        self.renderer.close()


def replay(model: mujoco.MjModel, data: mujoco.MjData, clip: MotionClip, indices: G1Indices,
           frames: int | None = None) -> Iterator[int]:
    """Pose ``data`` at each frame of ``clip`` in turn, kinematically (no physics), yielding the frame.

    qpos of the floating base and the joints comes from the clip; the rest of qpos (props) is kept.
    """
    for t in range(clip.num_frames if frames is None else min(frames, clip.num_frames)):
        data.qpos[indices.root_qpos] = np.concatenate((clip.root_pos[t], clip.root_quat[t]))
        data.qpos[indices.joint_qpos] = clip.joint_pos[t]
        mujoco.mj_kinematics(model, data)
        # What rendering reads beyond the bodies: the tracking camera follows the subtree centre of mass.
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        yield t
