"""Offscreen and on-screen rendering of one environment, with the interaction targets drawn as markers."""

from __future__ import annotations

import os

import mujoco
import numpy as np

# Target markers: root, wrists, feet of g_inter, drawn as translucent spheres.
_MARKER_RGBA = np.array([0.1, 0.8, 0.3, 0.6], dtype=np.float32)
_MARKER_RADIUS = 0.035


def _add_markers(scene: mujoco.MjvScene, positions: np.ndarray) -> None:
    for pos in positions:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom], type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=np.array([_MARKER_RADIUS, 0, 0]), pos=np.asarray(pos, dtype=np.float64),
            mat=np.eye(3).reshape(-1), rgba=_MARKER_RGBA,
        )
        scene.ngeom += 1


_SEGMENT_RGBA = np.array([0.95, 0.55, 0.1, 0.8], dtype=np.float32)
_SEGMENT_RADIUS = 0.02


def _add_segments(scene: mujoco.MjvScene, segments: np.ndarray) -> None:
    """Capsules between point pairs (S, 2, 3), e.g. a human skeleton's bones."""
    for start, end in np.asarray(segments, dtype=np.float64):
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=np.zeros(3), pos=np.zeros(3),
                            mat=np.eye(3).reshape(-1), rgba=_SEGMENT_RGBA)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, _SEGMENT_RADIUS, start, end)
        scene.ngeom += 1


class OffscreenRenderer:
    """RGB frames from a named camera; works headless with MUJOCO_GL=egl (or osmesa)."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        try:
            self._renderer = mujoco.Renderer(model, height=height, width=width)
        except Exception as error:  # the GL backend reports many different exception types
            raise RuntimeError(
                f"offscreen rendering failed ({error}); on a machine without a display set MUJOCO_GL=egl "
                f"(or MUJOCO_GL=osmesa) before importing mujoco (current: {os.environ.get('MUJOCO_GL')!r})"
            ) from error
        self._option = mujoco.MjvOption()

    def render(self, data: mujoco.MjData, camera: str, markers: np.ndarray | None = None,
               model: mujoco.MjModel | None = None, segmentation: bool = False,
               segments: np.ndarray | None = None) -> np.ndarray:
        """RGB (H, W, 3) uint8, or with ``segmentation`` (H, W, 2) int32: the object id and the object
        type (``mjtObj``, geoms are ``mjOBJ_GEOM``) seen at each pixel, -1 for none.

        ``markers``: points (N, 3) drawn as green spheres; ``segments``: point pairs (S, 2, 3) drawn
        as orange capsules (a reference human's bones).

        ``model``: the model of ``data`` when it is not the renderer's (a sub-environment's own copy
        with resized props); it must share the renderer model's assets."""
        if model is None:
            self._renderer.update_scene(data, camera=camera)
        else:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cam.fixedcamid < 0:
                raise ValueError(f"the model has no camera {camera!r}")
            mujoco.mjv_updateScene(model, data, self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL,
                                   self._renderer.scene)
        if markers is not None and not segmentation:
            _add_markers(self._renderer.scene, markers)
        if segments is not None and not segmentation:
            _add_segments(self._renderer.scene, segments)
        if not segmentation:
            return self._renderer.render().copy()
        self._renderer.enable_segmentation_rendering()
        try:
            return self._renderer.render().copy()
        finally:
            self._renderer.disable_segmentation_rendering()

    def close(self) -> None:
        self._renderer.close()


def has_display() -> bool:
    """Whether an on-screen window can be opened (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class HumanViewer:
    """MuJoCo's passive viewer window, synchronised on each render call."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        import mujoco.viewer

        # GLFW aborts the process (not an exception) when there is no display, so check first.
        if not has_display():
            raise RuntimeError("render_mode='human' needs a display (DISPLAY or WAYLAND_DISPLAY is unset); "
                               "use render_mode='rgb_array' on headless machines")
        try:
            self._viewer = mujoco.viewer.launch_passive(model, data)
        except Exception as error:
            raise RuntimeError(f"render_mode='human' needs a display ({error}); use render_mode='rgb_array' "
                               f"on headless machines") from error

    def render(self, markers: np.ndarray | None = None) -> None:
        with self._viewer.lock():
            self._viewer.user_scn.ngeom = 0
            if markers is not None:
                _add_markers(self._viewer.user_scn, markers)
        self._viewer.sync()

    def close(self) -> None:
        self._viewer.close()
