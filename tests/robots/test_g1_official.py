"""An official-layout G1 MJCF (meshes, default classes, its own camera, floor, light, sensors, keyframe;
no armature, actuators or effort limits) is instrumented like the built-in model and stands like it."""

from __future__ import annotations

import copy
import logging
from pathlib import Path

import mujoco
import numpy as np
import pytest

from zerowbc_envs.robots import g1, g1_data

# Collision boxes in the link frame (low corner, high corner). The foot's sole is 3.5 cm below the
# ankle like the built-in model's contact spheres, so both models stand at the same height. The
# foot is taller than wide, so MuJoCo's geom_size of the mesh (its principal half sizes) does
# not give the sole's depth.
_FOOT_BOX = ((-0.06, -0.03, -0.035), (0.13, 0.03, 0.05))
_TORSO_BOX = ((-0.06, -0.08, 0.08), (0.06, 0.08, 0.32))
_PELVIS_BOX = ((-0.05, -0.08, -0.11), (0.05, 0.08, -0.02))
_LINK_BOX = ((-0.02, -0.02, -0.02), (0.02, 0.02, 0.02))
_FILE_CAMERA_POS = (0.0, -3.0, 0.3)


def _box_triangles(low: tuple[float, ...], high: tuple[float, ...]) -> np.ndarray:
    """(12, 3, 3) triangles of an axis-aligned box, counter-clockwise seen from outside."""
    bounds = np.array((low, high))
    triangles = []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3  # e_u x e_v = e_axis
        for side in (0, 1):
            quad = []
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)):
                point = np.empty(3)
                point[axis], point[u], point[v] = bounds[side, axis], bounds[a, u], bounds[b, v]
                quad.append(point)
            if side == 0:  # the low face looks along -axis
                quad.reverse()
            triangles += [(quad[0], quad[1], quad[2]), (quad[0], quad[2], quad[3])]
    return np.array(triangles)


def _write_binary_stl(path: Path, triangles: np.ndarray) -> None:
    record = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
    rows = np.zeros(len(triangles), dtype=record)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    rows["normal"] = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    rows["vertices"] = triangles
    path.write_bytes(b"zerowbc test box".ljust(80, b" ") + np.uint32(len(rows)).tobytes() + rows.tobytes())


def _vec(values) -> str:
    return " ".join(f"{float(x):.9g}" for x in values)


def _body_xml(link: g1_data.LinkData, children: dict[str, list[g1_data.LinkData]]) -> str:
    if link.joint is None:  # named unlike the built-in model's floating_base_joint
        joint = '<freejoint name="floating_base"/>'
    else:
        joint = f'<joint name="{link.joint.name}" axis="{_vec(link.joint.axis)}" range="{_vec(link.joint.range)}"/>'
    if link.name in g1.FOOT_BODIES:
        geoms = '<geom class="visual" mesh="foot"/><geom class="collision" mesh="foot"/>'
    elif link.name in ("pelvis", "torso_link"):
        mesh = link.name.removesuffix("_link")
        geoms = f'<geom class="visual" mesh="{mesh}"/><geom class="collision" mesh="{mesh}"/>'
    else:
        geoms = '<geom class="visual" mesh="link"/>'
    extras = ""
    if link.name == "pelvis":
        extras = (f'<camera name="tracking" pos="{_vec(_FILE_CAMERA_POS)}" xyaxes="1 0 0 0 0 1" mode="trackcom"/>'
                  '<site name="imu_in_pelvis" pos="0.04525 0 -0.08339"/>')
    inner = "".join(_body_xml(child, children) for child in children.get(link.name, []))
    childclass = ' childclass="g1"' if link.name == "pelvis" else ""
    return (f'<body name="{link.name}" pos="{_vec(link.pos)}" quat="{_vec(link.quat)}"{childclass}>'
            f'<inertial pos="{_vec(link.com)}" quat="{_vec(link.inertia_quat)}" mass="{link.mass}" '
            f'diaginertia="{_vec(link.inertia)}"/>{joint}{geoms}{extras}{inner}</body>\n')


def official_layout_xml() -> str:
    """The project's kinematics in the layout of Unitree's and Menagerie's G1 files."""
    children: dict[str, list[g1_data.LinkData]] = {}
    for link in g1_data.LINKS:
        children.setdefault(link.parent, []).append(link)
    stand = _vec((0, 0, g1_data.PUBLISHED_PELVIS_HEIGHT_M, 1, 0, 0, 0, *np.zeros(29)))
    return f"""<mujoco model="g1_29dof">
  <compiler angle="radian" meshdir="meshes"/>
  <option timestep="0.002" cone="elliptic"/>
  <default>
    <motor ctrlrange="-1 1" gear="2"/>
    <default class="g1">
      <site size="0.02" group="4"/>
      <default class="visual"><geom type="mesh" contype="0" conaffinity="0" group="2" density="0"/></default>
      <default class="collision"><geom type="mesh" contype="1" conaffinity="1" group="3"/></default>
    </default>
  </default>
  <asset>
    <mesh name="foot" file="foot.STL"/>
    <mesh name="torso" file="torso.STL"/>
    <mesh name="pelvis" file="pelvis.STL"/>
    <mesh name="link" file="link.STL"/>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64"/>
    <material name="floor_material" texture="grid"/>
  </asset>
  <worldbody>
    <light name="sun" type="directional" pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="5 5 0.1" material="floor_material"/>
    {next(_body_xml(link, children) for link in children["world"])}
  </worldbody>
  <sensor>
    <gyro name="imu_gyro" site="imu_in_pelvis"/>
    <framepos name="pelvis_pos" objtype="site" objname="imu_in_pelvis"/>
  </sensor>
  <keyframe><key name="stand" qpos="{stand}"/></keyframe>
</mujoco>
"""


@pytest.fixture(scope="module")
def official_xml(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("g1_official")
    (folder / "meshes").mkdir()
    for name, box in (("foot", _FOOT_BOX), ("torso", _TORSO_BOX), ("pelvis", _PELVIS_BOX), ("link", _LINK_BOX)):
        _write_binary_stl(folder / "meshes" / f"{name}.STL", _box_triangles(*box))
    path = folder / "g1_29dof.xml"
    path.write_text(official_layout_xml())
    return path


@pytest.fixture(scope="module")
def official_model(official_xml) -> mujoco.MjModel:
    return g1.build_g1_model(official_xml)


@pytest.fixture(scope="module")
def builtin_model() -> mujoco.MjModel:
    return g1.build_g1_model()


def _id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str) -> int:
    return mujoco.mj_name2id(model, objtype, name)


def test_builds_from_another_directory_with_published_joint_values(official_xml, tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)  # meshdir is relative to the file, not to the working directory
    caplog.set_level(logging.INFO, logger="zerowbc_envs.robots")
    model = g1.build_g1_model(official_xml)
    assert model.nmesh == 4 and mujoco.mjtGeom.mjGEOM_MESH in model.geom_type
    joints = [_id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in g1.JOINT_NAMES]
    np.testing.assert_allclose(model.dof_armature[model.jnt_dofadr[joints]],
                               [g1_data.JOINTS[name].armature for name in g1.JOINT_NAMES])
    effort = np.array([g1_data.JOINTS[name].effort for name in g1.JOINT_NAMES])
    np.testing.assert_allclose(model.jnt_actfrcrange[joints], np.stack((-effort, effort), axis=1))
    assert model.jnt_actfrclimited[joints].all()
    applied = [r.getMessage() for r in caplog.records if "applied ZeroWBC armature" in r.getMessage()]
    assert len(applied) == 1
    assert "to 29 joints and effort limits to 29 joints of" in applied[0] and "keep_file_values=True" in applied[0]
    # The file's <option> and main-class <motor> defaults do not reach the instrumented model.
    assert model.opt.timestep == 0.005 and model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert (model.actuator_gear[:, 0] == 1).all() and not model.actuator_ctrllimited.any()
    assert model.nu == 29 and model.nkey == 0


def test_keep_file_values_keeps_zero_armature(official_xml, caplog):
    caplog.set_level(logging.INFO, logger="zerowbc_envs.robots")
    model = g1.build_g1_model(official_xml, keep_file_values=True)
    joints = [_id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in g1.JOINT_NAMES]
    assert (model.dof_armature[model.jnt_dofadr[joints]] == 0).all()
    assert not model.jnt_actfrclimited[joints].any()
    assert not any("applied ZeroWBC armature" in r.getMessage() for r in caplog.records)


def test_file_elements_named_like_ours_are_renamed(official_xml, official_model, builtin_model, caplog):
    caplog.set_level(logging.INFO, logger="zerowbc_envs.robots")
    g1.build_g1_spec(official_xml)
    renamed = [r.getMessage() for r in caplog.records if "renamed the file's" in r.getMessage()]
    assert len(renamed) == 1 and "camera 'tracking' -> 'mjcf_tracking'" in renamed[0]
    model, obj = official_model, mujoco.mjtObj
    pelvis, torso = (_id(model, obj.mjOBJ_BODY, name) for name in ("pelvis", "torso_link"))
    ours, chest, theirs = (_id(model, obj.mjOBJ_CAMERA, name)
                           for name in (g1.TRACKING_CAMERA, g1.CHEST_CAMERA, "mjcf_tracking"))
    assert model.cam_bodyid[ours] == pelvis and model.cam_bodyid[chest] == torso and model.cam_bodyid[theirs] == pelvis
    builtin_tracking = _id(builtin_model, obj.mjOBJ_CAMERA, g1.TRACKING_CAMERA)
    np.testing.assert_allclose(model.cam_pos[ours], builtin_model.cam_pos[builtin_tracking])
    np.testing.assert_allclose(model.cam_pos[theirs], _FILE_CAMERA_POS)
    # Their floor plane gave way to ours; their texture, material and light live on, renamed and still linked.
    planes = np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
    assert planes.tolist() == [_id(model, obj.mjOBJ_GEOM, g1.FLOOR_GEOM)]
    material = _id(model, obj.mjOBJ_MATERIAL, "mjcf_floor_material")
    assert model.mat_texid[material, mujoco.mjtTextureRole.mjTEXROLE_RGB] == _id(model, obj.mjOBJ_TEXTURE, "mjcf_grid")
    assert _id(model, obj.mjOBJ_LIGHT, "mjcf_sun") >= 0 and _id(model, obj.mjOBJ_SITE, "imu_in_pelvis") >= 0
    # Their sensors are gone; ours read the same bodies as in the built-in model.
    assert _id(model, obj.mjOBJ_SENSOR, "imu_gyro") < 0 and model.nsensordata == builtin_model.nsensordata
    indices = g1.G1Indices.from_model(model)
    assert indices.contact_body_names == g1.G1Indices.from_model(builtin_model).contact_body_names


@pytest.mark.parametrize("pose", ["zero", "default", "tilted"])
def test_standing_height_puts_mesh_soles_on_the_floor(official_model, builtin_model, pose):
    joint_pos = {"zero": np.zeros(29), "default": g1_data.default_joint_pos(), "tilted": g1_data.default_joint_pos()
                 + 0.3 * np.isin(g1.JOINT_NAMES, ("left_ankle_pitch_joint", "right_ankle_roll_joint"))}[pose]
    height = g1.standing_root_height(official_model, joint_pos)
    if pose != "tilted":  # flat feet: the sole box sits where the built-in model's contact spheres end
        assert height == pytest.approx(g1.standing_root_height(builtin_model, joint_pos), abs=1e-3)
    # Independently of how the height is computed: the feet just touch the floor.
    model = official_model
    data = mujoco.MjData(model)
    indices = g1.G1Indices.from_model(model)
    data.qpos[indices.root_qpos] = (0, 0, height, 1, 0, 0, 0)
    data.qpos[indices.joint_qpos] = joint_pos
    mujoco.mj_forward(model, data)
    floor = _id(model, mujoco.mjtObj.mjOBJ_GEOM, g1.FLOOR_GEOM)
    feet = [g for g in range(model.ngeom) if model.geom_bodyid[g] in indices.foot_body_ids and model.geom_contype[g]]
    gaps = [mujoco.mj_geomDistance(model, data, floor, g, 0.5, None) for g in feet]
    assert min(gaps) == pytest.approx(0.0, abs=1e-4)


def _hold_default_pose(model: mujoco.MjModel, seconds: float) -> tuple[np.ndarray, float]:
    """Pelvis heights under PD towards the default pose (the env's reset ctrl) and the final torso uprightness."""
    model = copy.deepcopy(model)  # the module's fixtures stay unscaled
    g1.scale_pd_gains(model, 8.0, np.sqrt(8.0))  # stiff enough to stand without a policy (see test_g1.py)
    joint_pos = g1_data.default_joint_pos()
    data = mujoco.MjData(model)
    indices = g1.G1Indices.from_model(model)
    data.qpos[indices.root_qpos] = (0.0, 0.0, g1.standing_root_height(model, joint_pos), 1.0, 0.0, 0.0, 0.0)
    data.qpos[indices.joint_qpos] = joint_pos
    data.ctrl[indices.actuators] = joint_pos
    heights = []
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        heights.append(data.qpos[indices.root_qpos[2]])
    torso = _id(model, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
    return np.array(heights), float(data.xmat[torso].reshape(3, 3)[2, 2])


def test_default_pose_held_as_with_the_builtin_model(official_model, builtin_model):
    theirs, their_up = _hold_default_pose(official_model, 2.0)
    ours, our_up = _hold_default_pose(builtin_model, 2.0)
    settled = int(0.5 / official_model.opt.timestep)
    assert np.ptp(theirs[settled:]) < 0.02 and np.ptp(ours[settled:]) < 0.02
    assert abs(theirs[-1] - ours[-1]) < 0.02 and abs(theirs[-1] - theirs[0]) < 0.03
    assert their_up > 0.99 and our_up > 0.99


def test_joint_errors_name_the_joint(official_xml):
    text = official_xml.read_text()
    missing = official_xml.with_name("broken_g1.xml")
    missing.write_text(text.replace('"waist_roll_joint"', '"some_other_joint"'))
    with pytest.raises(ValueError, match="missing G1 joints.*waist_roll_joint"):
        g1.build_g1_model(missing)
    legacy = official_xml.with_name("old_g1.xml")
    legacy.write_text(text.replace('"left_elbow_joint"', '"left_elbow_pitch_joint"'))
    with pytest.raises(ValueError, match="left_elbow_pitch_joint.*old G1 naming"):
        g1.build_g1_model(legacy)
