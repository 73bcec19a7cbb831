"""The synthetic egocentric interaction dataset: scene layouts, procedural human motions, instructions."""

from __future__ import annotations

import os

# MuJoCo picks its GL backend when first imported, and this package renders offscreen: on a machine
# without a display default to EGL (set MUJOCO_GL to override), before any submodule imports mujoco.
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")
