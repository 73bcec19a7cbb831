"""Editing an external G1 MJCF with MjSpec so that ZeroWBC's instrumentation fits in it.

Pure spec surgery, used by :func:`zerowbc_envs.robots.g1.load_external_g1`: fill joint values the
file leaves to its loading framework, replace its ground plane, and move its elements out of the
way of the names the instrumentation adds (MjSpec resolves references by name at compile time, so
a rename must update every reference by hand).
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np

from zerowbc_envs.robots.g1_data import JOINT_NAMES, JOINTS

logger = logging.getLogger(__name__)


def apply_published_joint_values(spec: mujoco.MjSpec, path: str) -> None:
    """Armature where the file has 0 and effort limits where it has none, from g1_data.JOINTS."""
    armature, effort = [], []
    for name in JOINT_NAMES:
        joint, published = spec.joint(name), JOINTS[name]
        if joint.armature == 0.0:
            joint.armature = published.armature
            armature.append(name)
        low, high = joint.actfrcrange
        if joint.actfrclimited == mujoco.mjtLimited.mjLIMITED_FALSE or high <= low:
            joint.actfrcrange = (-published.effort, published.effort)
            joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
            effort.append(name)
    if armature or effort:
        logger.info("applied ZeroWBC armature to %d joints and effort limits to %d joints of %s (the file leaves "
                    "them unset); pass keep_file_values=True to keep the file's", len(armature), len(effort), path)


def _is_ground_plane(geom: mujoco.MjsGeom) -> bool:
    return (geom.type == mujoco.mjtGeom.mjGEOM_PLANE and geom.frame is None and abs(geom.pos[2]) < 1e-9
            and geom.alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT
            and np.allclose(np.asarray(geom.quat) / np.linalg.norm(geom.quat), (1, 0, 0, 0)))


def delete_ground_planes(spec: mujoco.MjSpec, floor: str) -> list[str]:
    """Delete the world's ground planes (z = 0, facing up); references to them now name ``floor``."""
    deleted = []
    for geom in list(spec.worldbody.geoms):
        if _is_ground_plane(geom):
            if geom.name:
                rewire(spec, mujoco.mjtObj.mjOBJ_GEOM, geom.name, floor)  # contact pairs now name ours
            deleted.append(repr(geom.name))
            spec.delete(geom)
    return deleted


def rename_colliding_elements(spec: mujoco.MjSpec, reserved: dict[mujoco.mjtObj, tuple[str, ...]], prefix: str,
                              path: str) -> list[str]:
    """Rename the file's elements that carry a ``reserved`` name to ``prefix + name``; returns what was renamed."""
    obj = mujoco.mjtObj
    find = {obj.mjOBJ_CAMERA: spec.camera, obj.mjOBJ_SITE: spec.site, obj.mjOBJ_GEOM: spec.geom,
            obj.mjOBJ_TEXTURE: spec.texture, obj.mjOBJ_MATERIAL: spec.material, obj.mjOBJ_LIGHT: spec.light}
    renamed = []
    for objtype, names in reserved.items():
        for name in names:
            element = find[objtype](name)
            if element is None:
                continue
            new = prefix + name
            while find[objtype](new) is not None:
                new += "_"
            check_not_wrapped(spec, objtype, name, path)
            rewire(spec, objtype, name, new)
            element.name = new
            renamed.append(f"{objtype.name.removeprefix('mjOBJ_').lower()} {name!r} -> {new!r}")
    return renamed


def rewire(spec: mujoco.MjSpec, objtype: mujoco.mjtObj, old: str, new: str) -> None:
    """Point the file's references to element ``old`` of kind ``objtype`` at ``new``.

    MjSpec references are names resolved at compile time; renaming an element does not update them.
    """
    obj = mujoco.mjtObj
    if objtype == obj.mjOBJ_TEXTURE:
        for material in spec.materials:
            for role, texture in enumerate(material.textures):
                if texture == old:
                    material.textures[role] = new
        for light in spec.lights:
            if light.texture == old:
                light.texture = new
    elif objtype == obj.mjOBJ_MATERIAL:
        for element in (*spec.geoms, *spec.sites, *spec.tendons, *spec.skins, *spec.flexes, *spec.meshes):
            if element.material == old:
                element.material = new
    elif objtype == obj.mjOBJ_GEOM:
        for pair in spec.pairs:
            pair.geomname1, pair.geomname2 = (new if n == old else n for n in (pair.geomname1, pair.geomname2))
    elif objtype == obj.mjOBJ_SITE:
        for equality in spec.equalities:
            if equality.objtype == objtype:
                equality.name1, equality.name2 = (new if n == old else n for n in (equality.name1, equality.name2))
    for group in spec.tuples:
        for i, (kind, name) in enumerate(zip(group.objtype, group.objname)):
            if kind == objtype and name == old:
                group.objname[i] = new


def check_not_wrapped(spec: mujoco.MjSpec, objtype: mujoco.mjtObj, name: str, path: str) -> None:
    """Tendon wraps name their sites and geoms too, but MjSpec cannot re-point them."""
    kind = {mujoco.mjtObj.mjOBJ_SITE: mujoco.MjsSite, mujoco.mjtObj.mjOBJ_GEOM: mujoco.MjsGeom}.get(objtype)
    if kind is None:
        return
    for tendon in spec.tendons:
        for wrap in tendon.path:
            if any(isinstance(e, kind) and e.name == name for e in (wrap.target, wrap.sidesite)):
                raise ValueError(f"{path}: tendon {tendon.name!r} wraps {name!r}, a name ZeroWBC's instrumentation "
                                 f"adds; rename it in the file")
