"""Egocentric rendering of a staged scene: the human's first view from the chest camera, with segmentation.

:class:`EgoRenderer` keeps one offscreen GL context, one MuJoCo render context and one
:class:`mujoco.MjvScene` for all scenes of a worker: creating the contexts costs about 0.5 s on
software EGL and a scene 12 ms, against 20-30 ms for a frame at 240x320. Every scene model from
:func:`zerowbc_envs.scene.layout.build_scene_model` has the same single floor texture and the
same visual settings, so each scene renders with the shared context once its floor texture is
uploaded. Images equal :class:`mujoco.Renderer`'s on the same model within 2 grey levels (the
infinite floor's texture offset follows the camera), and do not depend on the scene drawn before.

Multisampling is off: on software rendering, resolving 4x MSAA took 30 ms of a 45 ms frame.

Offscreen on a headless machine needs ``MUJOCO_GL=egl`` (or ``osmesa``) before mujoco is imported;
the package :mod:`generation.data` defaults it to EGL.

Segmentation labels every pixel with the index of the prop it shows (in ``spec.props`` order), or
-1 for the room (floor, walls, background); it equals :class:`mujoco.Renderer`'s segmentation
mapped to props.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from generation.data.camera import ChestCamera
from zerowbc_envs.scene.layout import EGO_CAMERA, SceneSpec, build_scene_model

DEFAULT_SIZE = (240, 320)  # (height, width): 4:3 like the chest camera; +-43 deg across covers props at +-40 deg
MAX_SCENE_GEOMS = 2000
_HIDDEN_GROUP = 5  # a geom group MjvOption hides by default


@dataclass
class EgoView:
    """A rendered view: ``rgb`` (H, W, 3) uint8; ``segmentation`` (H, W) int16 prop index or -1 (None if not asked)."""

    rgb: np.ndarray
    segmentation: np.ndarray | None = None

    def prop_fraction(self, index: int) -> float:
        """Share of the image's pixels that show prop ``index``."""
        if self.segmentation is None:
            raise ValueError("render with segmentation=True to measure props")
        return float(np.mean(self.segmentation == index))


class EgoRenderer:
    """Offscreen renderer of staged scenes at a fixed image ``size`` = (height, width). Not thread-safe.

    One per process; :meth:`close` (or leaving a ``with`` block) frees the GL context, as does
    garbage collection.
    """

    def __init__(self, size: tuple[int, int] = DEFAULT_SIZE) -> None:
        height, width = (int(s) for s in size)
        if not (8 <= height <= 4096 and 8 <= width <= 4096):
            raise ValueError(f"image size must be 8..4096 pixels a side, got {size}")
        self.size = (height, width)
        self._gl = mujoco.GLContext(width, height)
        self._gl.make_current()
        # The shared context is built from an empty scene: the same texture slots and visual settings.
        self._canvas = self._model(SceneSpec())
        self._con = mujoco.MjrContext(self._canvas, mujoco.mjtFontScale.mjFONTSCALE_50.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # as mujoco.Renderer, for equal images
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        # One MjvScene for all models: allocating one costs ~12 ms, and it depends on the model only
        # through skins and flexes, which scene models do not have.
        self._scene = mujoco.MjvScene(self._canvas, maxgeom=MAX_SCENE_GEOMS)

    def _model(self, spec: SceneSpec) -> mujoco.MjModel:
        model = build_scene_model(spec, self.size)
        model.vis.quality.offsamples = 0
        return model

    def scene_model(self, spec: SceneSpec, cam_pos: np.ndarray, cam_quat: np.ndarray,
                    fovy: float) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """The compiled scene with its ego camera at ``cam_pos`` (3,), ``cam_quat`` (4, wxyz), ``fovy`` (deg)."""
        model = self._model(spec)
        cam = model.camera(EGO_CAMERA).id
        model.cam_pos[cam] = cam_pos
        model.cam_quat[cam] = cam_quat
        model.cam_fovy[cam] = fovy
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        return model, data

    def render(self, spec: SceneSpec, cam_pos: np.ndarray, cam_quat: np.ndarray, fovy: float,
               segmentation: bool = False, extra: Callable[[mujoco.MjvScene], None] | None = None) -> EgoView:
        """Render ``spec`` from a camera pose (see :meth:`scene_model`).

        ``extra(scene)`` may add geoms to the :class:`mujoco.MjvScene` before it is drawn (markers,
        a skeleton); the segmentation leaves them out.
        """
        model, data = self.scene_model(spec, cam_pos, cam_quat, fovy)
        self._camera.fixedcamid = model.camera(EGO_CAMERA).id
        return self._draw(model, data, _prop_of_body(model, spec) if segmentation else None, extra)

    def render_camera(self, spec: SceneSpec, camera: ChestCamera, x: float, y: float, yaw: float,
                      segmentation: bool = False) -> EgoView:
        """The view of ``camera`` worn by a person standing at (x, y) facing ``yaw``."""
        pos, quat = camera.world_pose(x, y, yaw)
        return self.render(spec, pos, quat, camera.fovy, segmentation)

    def _draw(self, model: mujoco.MjModel, data: mujoco.MjData, prop_of_body: np.ndarray | None,
              extra: Callable[[mujoco.MjvScene], None] | None) -> EgoView:
        self._gl.make_current()
        if model.ntex != self._canvas.ntex or np.any(model.tex_width != self._canvas.tex_width) \
                or np.any(model.tex_height != self._canvas.tex_height) or model.nskin or model.nflex:
            raise ValueError("the scene's textures, skins or flexes do not match the shared render context")
        for tex in range(model.ntex):
            mujoco.mjr_uploadTexture(model, self._con, tex)
        scene = self._scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = False
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        # Twice: an infinite plane is placed (its texture offset) from the scene's camera of the update
        # before, so one update would make an image depend on the scene rendered before it.
        for _ in range(2):
            mujoco.mjv_updateScene(model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value,
                                   scene)
        if extra is not None:
            extra(scene)
        mujoco.mjr_render(self._rect, scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        rgb = np.flipud(self._rgb).copy()  # OpenGL rows start at the bottom
        if prop_of_body is None:
            return EgoView(rgb)
        # The segmentation pass draws the props alone: the floor and walls never hide a prop (every prop
        # stands on the floor inside the walls), and leaving them out saves most of the pass.
        room = prop_of_body[model.geom_bodyid] < 0
        model.geom_group[room] = _HIDDEN_GROUP
        mujoco.mjv_updateScene(model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value, scene)
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        mujoco.mjr_render(self._rect, scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        ids = np.flipud(self._rgb).astype(np.int32)
        segid = ids[..., 0] + (ids[..., 1] << 8) + (ids[..., 2] << 16)  # 0 = background, i + 1 = scene geom i
        lookup = np.full(scene.ngeom + 1, -1, dtype=np.int16)
        for i in range(scene.ngeom):
            geom = scene.geoms[i]
            if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid >= 0:
                lookup[i + 1] = prop_of_body[model.geom_bodyid[geom.objid]]
        return EgoView(rgb, lookup[np.clip(segid, 0, scene.ngeom)])

    def close(self) -> None:
        if getattr(self, "_con", None) is not None:
            self._gl.make_current()
            self._con.free()
            self._con = None
        if getattr(self, "_gl", None) is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> EgoRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001  (interpreter shutdown: nothing left to free)
            pass


def _prop_of_body(model: mujoco.MjModel, spec: SceneSpec) -> np.ndarray:
    """(nbody,) index in ``spec.props`` of each body that is a prop, else -1."""
    out = np.full(model.nbody, -1, dtype=np.int16)
    for index, name in enumerate(spec.body_names()):
        out[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)] = index
    return out
