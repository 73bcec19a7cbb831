"""The Unitree G1 29-DoF as a MuJoCo model, built from its published numbers.

:func:`build_g1_spec` assembles the robot with :class:`mujoco.MjSpec` from the
tables in :mod:`zerowbc_envs.robots.g1_data`: explicit link inertias, hinge
joints with rotor armature and effort limits, capsule/sphere/box collision
geoms, position actuators with the gains of DESIGN.md, sites for the tracked and
interaction bodies, the sensors the tracking task reads, a chest camera and a
floor. ``mjcf_path`` swaps in an external (official) G1 MJCF instead (see
:func:`load_external_g1`); its joint names are checked and the same
instrumentation is added to it, under the same names.

MjSpec is used rather than ``dm_control.mjcf``: it is MuJoCo's own editing API,
compiles without an XML round trip, and can open and modify an external MJCF
(meshes included) in place, which the external-model option needs.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.robots import g1_data, mjcf_import
from zerowbc_envs.robots.g1_data import JOINT_NAMES, JOINTS, LEGACY_JOINT_NAMES, LINKS

logger = logging.getLogger(__name__)

ROOT_BODY = "pelvis"
# The field's 14 tracked bodies (MPJPE and the critic), in this order.
TRACKED_BODIES: tuple[str, ...] = (
    "pelvis", "torso_link",
    "left_hip_roll_link", "left_knee_link", "left_ankle_roll_link",
    "right_hip_roll_link", "right_knee_link", "right_ankle_roll_link",
    "left_shoulder_roll_link", "left_elbow_link", "left_wrist_yaw_link",
    "right_shoulder_roll_link", "right_elbow_link", "right_wrist_yaw_link",
)
# The five interaction bodies of g_inter, in the paper's order.
INTERACTION_KEYS: tuple[str, ...] = ("root", "left_wrist", "right_wrist", "left_foot", "right_foot")
INTERACTION_BODIES: tuple[str, ...] = (
    "pelvis", "left_wrist_yaw_link", "right_wrist_yaw_link", "left_ankle_roll_link", "right_ankle_roll_link",
)
# Bodies allowed to touch things without penalty (feet and hands).
CONTACT_ALLOWED_BODIES: tuple[str, ...] = (
    "left_ankle_roll_link", "right_ankle_roll_link", "left_wrist_yaw_link", "right_wrist_yaw_link",
)
FOOT_BODIES: tuple[str, ...] = ("left_ankle_roll_link", "right_ankle_roll_link")
CHEST_CAMERA = "chest_camera"
TRACKING_CAMERA = "tracking"  # the follow camera of rgb_array rendering
FLOOR_GEOM = "floor"
_SKY_TEXTURE, _GRID_TEXTURE, _FLOOR_MATERIAL, _SUN_LIGHT = "sky", "grid", "floor_material", "sun"
# An external file's elements that carry a name the instrumentation needs get this prefix.
FILE_NAME_PREFIX = "mjcf_"

# Actuator gains from rotor armature: natural frequency 10 Hz, damping ratio 2.
NATURAL_FREQ_HZ = 10.0
DAMPING_RATIO = 2.0

# Collision capsules in the link frame: (link, from, to, radius). Each capsule runs
# along the bone towards the child joint; the numbers are chosen to match the
# G1's silhouette (thigh about 11 cm thick, shin 8 cm, upper arm 7 cm).
_CAPSULES: tuple[tuple[str, tuple[float, float, float], tuple[float, float, float], float], ...] = (
    ("pelvis", (0.0, -0.07, -0.06), (0.0, 0.07, -0.06), 0.07),
    ("left_hip_yaw_link", (0.0, 0.0, 0.0), (-0.06, 0.0, -0.14), 0.055),
    ("left_knee_link", (0.005, 0.0, -0.05), (0.0, 0.0, -0.25), 0.04),
    ("left_shoulder_roll_link", (0.0, 0.004, -0.03), (0.0, 0.006, -0.10), 0.035),
    ("left_shoulder_yaw_link", (0.0, 0.0, -0.02), (0.015, 0.0, -0.08), 0.034),
    ("left_elbow_link", (0.015, 0.0, -0.003), (0.07, 0.0, -0.008), 0.03),
    ("left_wrist_pitch_link", (0.005, 0.0, 0.0), (0.035, 0.0, 0.0), 0.026),
    ("left_wrist_yaw_link", (0.03, 0.0, 0.0), (0.11, 0.0, 0.0), 0.03),
)
# Torso box (half sizes) and head sphere in the torso frame.
_TORSO_BOX = ((0.0, 0.0, 0.17), (0.065, 0.09, 0.12))
_HEAD_SPHERE = ((0.0, 0.0, 0.40), 0.075)
# Four contact spheres under each foot (ankle_roll_link frame); sole 3.5 cm below the ankle.
_FOOT_SPHERES = ((-0.05, 0.025), (-0.05, -0.025), (0.12, 0.03), (0.12, -0.03))
_FOOT_SPHERE_Z = -0.025
_FOOT_SPHERE_RADIUS = 0.01
# Chest camera on the torso: 1.04 m above the floor in the zero pose, pitched 20 deg down.
_CAMERA_POS = (0.08, 0.0, 0.20)
_CAMERA_PITCH_DEG = 20.0

# Collision filtering: robot geoms collide with the world and with each other.
_ROBOT_CONTYPE = 1
_ROBOT_CONAFFINITY = 1
# Pairs whose geoms overlap by construction at the hips, waist and shoulders.
_EXCLUDED_PAIRS = (
    ("pelvis", "left_hip_yaw_link"), ("pelvis", "right_hip_yaw_link"),
    ("pelvis", "torso_link"),
    ("torso_link", "left_shoulder_roll_link"), ("torso_link", "right_shoulder_roll_link"),
    ("left_hip_yaw_link", "right_hip_yaw_link"),
)

_ROBOT_RGBA = (0.72, 0.74, 0.78, 1.0)
_DARK_RGBA = (0.2, 0.2, 0.22, 1.0)


@dataclass(frozen=True)
class ActuatorGains:
    """Per-joint PD gains and action scale in :data:`JOINT_NAMES` order."""

    kp: np.ndarray
    kd: np.ndarray
    effort: np.ndarray
    action_scale: np.ndarray


def actuator_gains() -> ActuatorGains:
    """kp = J w^2, kd = 2 zeta J w from rotor armature J; scale = 0.25 tau_max / kp."""
    omega = 2.0 * math.pi * NATURAL_FREQ_HZ
    armature = np.array([JOINTS[name].armature for name in JOINT_NAMES])
    effort = np.array([JOINTS[name].effort for name in JOINT_NAMES])
    kp = armature * omega**2
    kd = 2.0 * DAMPING_RATIO * armature * omega
    return ActuatorGains(kp=kp, kd=kd, effort=effort, action_scale=0.25 * effort / kp)


def _add_links(spec: mujoco.MjSpec) -> None:
    bodies = {"world": spec.worldbody}
    for link in LINKS:
        body = bodies[link.parent].add_body(
            name=link.name, pos=link.pos, quat=link.quat,
            mass=link.mass, ipos=link.com, iquat=link.inertia_quat, inertia=link.inertia,
        )
        body.explicitinertial = True
        if link.joint is None:
            body.add_freejoint(name="floating_base_joint")
        else:
            body.add_joint(
                name=link.joint.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=link.joint.axis,
                range=link.joint.range, limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                armature=link.joint.armature,
                actfrcrange=(-link.joint.effort, link.joint.effort),
                actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            )
        bodies[link.name] = body


def _add_geoms(spec: mujoco.MjSpec) -> None:
    def collision(body: mujoco.MjsBody, rgba=_ROBOT_RGBA, **kwargs) -> None:
        geom = body.add_geom(contype=_ROBOT_CONTYPE, conaffinity=_ROBOT_CONAFFINITY, group=1,
                             density=0.0, rgba=rgba, **kwargs)
        geom.condim = 3

    capsule = mujoco.mjtGeom.mjGEOM_CAPSULE
    for name, start, end, radius in _CAPSULES:
        for side_name, sign in ((name, 1.0), (name.replace("left_", "right_", 1), -1.0)):
            a = (start[0], sign * start[1], start[2])
            b = (end[0], sign * end[1], end[2])
            collision(spec.body(side_name), type=capsule, fromto=(*a, *b), size=(radius, 0, 0))
    torso = spec.body("torso_link")
    collision(torso, type=mujoco.mjtGeom.mjGEOM_BOX, pos=_TORSO_BOX[0], size=_TORSO_BOX[1])
    collision(torso, rgba=_DARK_RGBA, type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=_HEAD_SPHERE[0],
              size=(_HEAD_SPHERE[1], 0, 0))
    for foot in FOOT_BODIES:
        body = spec.body(foot)
        for x, y in _FOOT_SPHERES:
            collision(body, rgba=_DARK_RGBA, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                      pos=(x, y, _FOOT_SPHERE_Z), size=(_FOOT_SPHERE_RADIUS, 0, 0))
        # Visual sole plate only (no contact, no mass).
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=(0.035, 0.0, _FOOT_SPHERE_Z),
                      size=(0.095, 0.035, 0.01), contype=0, conaffinity=0, group=2, density=0.0,
                      rgba=_DARK_RGBA)
    for a, b in _EXCLUDED_PAIRS:
        spec.add_exclude(bodyname1=a, bodyname2=b)


def build_g1_spec(mjcf_path: str | os.PathLike | None = None, *, keep_file_values: bool = False) -> mujoco.MjSpec:
    """The G1 with actuators, sites, sensors, cameras and floor, ready to compile.

    With ``mjcf_path`` the robot comes from that file instead (an official G1
    MJCF, see :func:`load_external_g1`); its 29 joint names must be Unitree's
    current ones (old names such as ``left_elbow_pitch_joint`` are rejected with
    the name to use). ``keep_file_values`` keeps the file's joint armature and
    effort limits even where it leaves them unset.
    """
    if mjcf_path is None:
        spec = build_bare_g1_spec()
    else:
        spec = load_external_g1(mjcf_path, keep_file_values=keep_file_values)
    reset = _configure_options(spec)
    if mjcf_path is not None and reset:
        logger.info("%s: <option> %s set to ZeroWBC's simulation settings", os.fspath(mjcf_path), ", ".join(reset))
    # Our elements take MuJoCo's built-in defaults, not the file's <default> classes
    # (a file's main-class gear, ctrlrange or contype would otherwise leak into them).
    pristine = mujoco.MjSpec()
    _add_actuators(spec, pristine.default)
    _add_sites_and_sensors(spec, pristine.default)
    _add_camera(spec, pristine.default)
    _add_floor_and_light(spec, pristine.default)
    return spec


def build_bare_g1_spec() -> mujoco.MjSpec:
    """Only the robot (links, joints, inertias, geoms), without actuators, sensors, cameras or floor."""
    spec = mujoco.MjSpec()
    spec.modelname = "zerowbc_g1"
    spec.compiler.degree = False  # the tables are in radians
    _add_links(spec)
    _add_geoms(spec)
    return spec


def load_external_g1(mjcf_path: str | os.PathLike, *, keep_file_values: bool = False) -> mujoco.MjSpec:
    """Open an external G1 MJCF, check its joints, and make room for the instrumentation.

    Official files (Unitree's ``g1_29dof.xml``, MuJoCo Menagerie's ``g1.xml``)
    bring meshes, default classes, their own cameras, lights, sites, sensors,
    actuators, keyframes and sometimes a floor. Relative ``meshdir`` paths are
    resolved against the file's folder, whatever the working directory. Then:

    * actuators, sensors and keyframes are deleted (ours replace them);
    * ground planes in the world body (at z = 0, facing up) are deleted: our
      ``floor`` replaces them, so the floor friction the domain randomization
      starts from is the same as for the built-in model;
    * the file's own elements named like ours (camera ``tracking``, texture
      ``grid``, ...) are renamed with :data:`FILE_NAME_PREFIX`, references to
      them updated, and one log line lists them. Renaming the file's elements,
      not ours, keeps ``render_camera("chest_camera")``, the sensor names read
      by :class:`G1Indices` and the ``floor`` of the randomization the same for
      every model;
    * joint armature left at 0 and effort limits left unset (the loading
      framework usually sets them) get the values of :data:`g1_data.JOINTS`,
      which the actuator gains assume, unless ``keep_file_values``.
    """
    path = os.fspath(mjcf_path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"G1 MJCF not found: {path!r}; pass the path of an existing .xml file")
    spec = mujoco.MjSpec.from_file(path)
    names = {joint.name for joint in spec.joints}
    legacy = sorted(names & set(LEGACY_JOINT_NAMES))
    if legacy:
        raise ValueError(
            f"{path}: joints {legacy} use an old G1 naming; this project needs the current 29-DoF names "
            f"(e.g. {LEGACY_JOINT_NAMES[legacy[0]]!r}). Use Unitree's 29-DoF rev 1.0 description."
        )
    missing = [name for name in JOINT_NAMES if name not in names]
    if missing:
        raise ValueError(f"{path}: missing G1 joints {missing}; expected Unitree's 29-DoF joint names")
    if spec.body(ROOT_BODY) is None:
        raise ValueError(f"{path}: no root body named {ROOT_BODY!r}")
    for element in (*spec.actuators, *spec.sensors, *spec.keys):
        spec.delete(element)
    floors = mjcf_import.delete_ground_planes(spec, FLOOR_GEOM)
    if floors:
        logger.info("%s: replaced the file's ground plane %s by ZeroWBC's %r", path, ", ".join(floors), FLOOR_GEOM)
    renamed = mjcf_import.rename_colliding_elements(spec, _instrumentation_names(), FILE_NAME_PREFIX, path)
    if renamed:
        logger.info("%s: renamed the file's %s (names ZeroWBC's instrumentation adds)", path, ", ".join(renamed))
    if not keep_file_values:
        mjcf_import.apply_published_joint_values(spec, path)
    return spec


def _instrumentation_names() -> dict[mujoco.mjtObj, tuple[str, ...]]:
    """The names the instrumentation adds, by kind (actuators and sensors: the file's are deleted)."""
    obj = mujoco.mjtObj
    return {
        obj.mjOBJ_CAMERA: (CHEST_CAMERA, TRACKING_CAMERA),
        obj.mjOBJ_SITE: tuple(body_site_name(body) for body in TRACKED_BODIES),
        obj.mjOBJ_GEOM: (FLOOR_GEOM,),
        obj.mjOBJ_TEXTURE: (_SKY_TEXTURE, _GRID_TEXTURE),
        obj.mjOBJ_MATERIAL: (_FLOOR_MATERIAL,),
        obj.mjOBJ_LIGHT: (_SUN_LIGHT,),
    }


def _configure_options(spec: mujoco.MjSpec) -> list[str]:
    """Set ZeroWBC's simulation options (MuJoCo's defaults otherwise); return the fields that changed."""
    reference = mujoco.MjSpec()  # kept alive while its option is read
    project = reference.option
    project.timestep = 0.005
    project.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    project.iterations = 10
    project.ls_iterations = 20
    fields = [f for f in dir(project) if not f.startswith("_")]
    changed = [f for f in fields if not np.array_equal(getattr(spec.option, f), getattr(project, f))]
    spec.option = project  # copied
    spec.compiler.autolimits = True
    return changed


def _add_actuators(spec: mujoco.MjSpec, default: mujoco.MjsDefault) -> None:
    gains = actuator_gains()
    for i, name in enumerate(JOINT_NAMES):
        actuator = spec.add_actuator(default=default, name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=float(gains.kp[i]), kv=float(gains.kd[i]))
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = (-float(gains.effort[i]), float(gains.effort[i]))


def body_site_name(body: str) -> str:
    return f"{body}_site"


def _add_sites_and_sensors(spec: mujoco.MjSpec, default: mujoco.MjsDefault) -> None:
    """One site per tracked body (at the body origin) with pose and velocity sensors,
    and one net-contact-force sensor per robot body."""
    for body in TRACKED_BODIES:
        spec.body(body).add_site(default=default, name=body_site_name(body), size=(0.01, 0, 0), group=5)
    site = mujoco.mjtObj.mjOBJ_SITE
    # Grouped by kind so that each quantity is one contiguous block of sensordata.
    for kind, sensor_type in (
        ("pos", mujoco.mjtSensor.mjSENS_FRAMEPOS),
        ("quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
        ("linvel", mujoco.mjtSensor.mjSENS_FRAMELINVEL),
        ("angvel", mujoco.mjtSensor.mjSENS_FRAMEANGVEL),
    ):
        for body in TRACKED_BODIES:
            spec.add_sensor(name=f"{body}_{kind}", type=sensor_type, objtype=site, objname=body_site_name(body))
    for body in robot_body_names(spec):
        # Contact sensor: data "force" (bit 1), reduce "netforce" (3), one slot.
        spec.add_sensor(name=f"{body}_contact", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=body, intprm=[2, 3, 1])


def robot_body_names(spec: mujoco.MjSpec) -> list[str]:
    """All bodies of the robot tree below (and including) the pelvis, in MuJoCo's order."""
    root = spec.body(ROOT_BODY)
    names: list[str] = []

    def visit(body: mujoco.MjsBody) -> None:
        names.append(body.name)
        for child in body.bodies:
            visit(child)

    visit(root)
    return names


def _add_camera(spec: mujoco.MjSpec, default: mujoco.MjsDefault) -> None:
    pitch = math.radians(_CAMERA_PITCH_DEG)
    # MuJoCo cameras look along -z with +y up: x = -y_torso, y tilted forward by the pitch.
    camera = spec.body("torso_link").add_camera(default=default, name=CHEST_CAMERA, pos=_CAMERA_POS, fovy=70.0)
    camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    camera.alt.xyaxes = (0.0, -1.0, 0.0, math.sin(pitch), 0.0, math.cos(pitch))


def _add_floor_and_light(spec: mujoco.MjSpec, default: mujoco.MjsDefault) -> None:
    # A file's own skybox is kept instead of ours (only one is drawn).
    if not any(t.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX for t in spec.textures):
        spec.add_texture(default=default, name=_SKY_TEXTURE, type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=256, height=1536,
                         rgb1=(0.45, 0.6, 0.78), rgb2=(0.05, 0.07, 0.1))
    texture = spec.add_texture(default=default, name=_GRID_TEXTURE, type=mujoco.mjtTexture.mjTEXTURE_2D,
                               builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                               rgb1=(0.25, 0.3, 0.35), rgb2=(0.18, 0.22, 0.26))
    material = spec.add_material(default=default, name=_FLOOR_MATERIAL, texrepeat=(8, 8), reflectance=0.1)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    spec.worldbody.add_geom(default=default, name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=(0, 0, 0.05),
                            material=_FLOOR_MATERIAL, contype=1, conaffinity=1, condim=3,
                            friction=(1.0, 0.005, 0.0001))
    spec.worldbody.add_light(default=default, name=_SUN_LIGHT, pos=(0, 0, 4), dir=(0.2, 0.2, -1),
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=(0.7, 0.7, 0.7), castshadow=0)
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    tracking = spec.body(ROOT_BODY).add_camera(default=default, name=TRACKING_CAMERA, pos=(0.0, -2.8, 0.4), fovy=50.0)
    tracking.mode = mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    tracking.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    tracking.alt.xyaxes = (1.0, 0.0, 0.0, 0.0, 0.15, 1.0)


def build_g1_model(mjcf_path: str | os.PathLike | None = None, *, keep_file_values: bool = False) -> mujoco.MjModel:
    return build_g1_spec(mjcf_path, keep_file_values=keep_file_values).compile()


def standing_root_height(model: mujoco.MjModel, joint_pos: np.ndarray) -> float:
    """Pelvis height that puts the lowest point of ``joint_pos``'s feet on the floor.

    The feet are the geoms of the foot bodies that collide with the floor: the
    built-in model's spheres, or an official file's spheres or meshes.
    """
    data = mujoco.MjData(model)
    indices = G1Indices.from_model(model)
    data.qpos[indices.root_qpos] = (0, 0, 1.0, 1, 0, 0, 0)
    data.qpos[indices.joint_qpos] = joint_pos
    mujoco.mj_kinematics(model, data)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    contype, conaffinity = (model.geom_contype[floor], model.geom_conaffinity[floor]) if floor >= 0 else (1, 1)
    foot_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in indices.foot_body_ids
                  and (model.geom_contype[g] & conaffinity or model.geom_conaffinity[g] & contype)]
    if not foot_geoms:
        raise ValueError(f"no geom of the foot bodies {FOOT_BODIES} collides with the floor")
    lowest = min(_lowest_point_z(model, data, g) for g in foot_geoms)
    return 1.0 - lowest


def _lowest_point_z(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> float:
    """World height of the lowest point of ``geom``: its centre plus the minimum of up . v over the shape."""
    up = data.geom_xmat[geom].reshape(3, 3)[2]  # the world z axis in the geom frame
    size = model.geom_size[geom]
    kind = model.geom_type[geom]
    shape = mujoco.mjtGeom
    if kind == shape.mjGEOM_MESH:  # vertices are stored in the geom frame
        mesh = model.geom_dataid[geom]
        start = model.mesh_vertadr[mesh]
        offset = float(np.min(model.mesh_vert[start:start + model.mesh_vertnum[mesh]] @ up))
    elif kind == shape.mjGEOM_SPHERE:
        offset = -size[0]
    elif kind == shape.mjGEOM_CAPSULE:
        offset = -abs(up[2]) * size[1] - size[0]
    elif kind == shape.mjGEOM_CYLINDER:
        offset = -abs(up[2]) * size[1] - size[0] * math.hypot(up[0], up[1])
    elif kind == shape.mjGEOM_ELLIPSOID:
        offset = -float(np.linalg.norm(up * size))
    elif kind == shape.mjGEOM_BOX:
        offset = -float(np.abs(up) @ size)
    else:  # height fields and SDFs: their bounding box in the geom frame
        centre, half = model.geom_aabb[geom, :3], model.geom_aabb[geom, 3:]
        offset = float(centre @ up - np.abs(up) @ half)
    return float(data.geom_xpos[geom, 2]) + offset


@dataclass(frozen=True)
class G1Indices:
    """Name-resolved index arrays into qpos, qvel, ctrl, bodies and sensordata."""

    root_qpos: np.ndarray  # (7,) position xyz + quaternion wxyz of the free joint
    root_qvel: np.ndarray  # (6,) world linear velocity + body-frame angular velocity
    joint_qpos: np.ndarray  # (29,)
    joint_qvel: np.ndarray  # (29,)
    actuators: np.ndarray  # (29,) actuator ids in JOINT_NAMES order
    joint_ids: np.ndarray  # (29,)
    tracked_body_ids: np.ndarray  # (14,)
    foot_body_ids: np.ndarray  # (2,)
    body_pos: np.ndarray  # (14, 3) sensordata indices of tracked-body positions
    body_quat: np.ndarray  # (14, 4)
    body_linvel: np.ndarray  # (14, 3)
    body_angvel: np.ndarray  # (14, 3)
    contact_force: np.ndarray  # (n_robot_bodies, 3)
    contact_body_names: tuple[str, ...]

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> G1Indices:
        def jid(name: str) -> int:
            index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if index < 0:
                raise ValueError(f"model has no joint {name!r}")
            return index

        def sensor_slice(name: str, dim: int) -> np.ndarray:
            index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if index < 0:
                raise ValueError(f"model has no sensor {name!r}; build it with build_g1_spec()")
            start = model.sensor_adr[index]
            return np.arange(start, start + dim)

        root = jid("floating_base_joint") if mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_JOINT, "floating_base_joint") >= 0 else _free_joint(model)
        joint_ids = np.array([jid(name) for name in JOINT_NAMES])
        body = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
        # The per-body net-force sensors (``<body>_contact``); other contact sensors (a scene's
        # robot-prop pairs) are read by name elsewhere.
        sensor_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, s) or "" for s in range(model.nsensor)]
        contact_names = tuple(
            name.removesuffix("_contact") for s, name in enumerate(sensor_names)
            if model.sensor_type[s] == mujoco.mjtSensor.mjSENS_CONTACT and name.endswith("_contact")
        )
        return cls(
            root_qpos=np.arange(model.jnt_qposadr[root], model.jnt_qposadr[root] + 7),
            root_qvel=np.arange(model.jnt_dofadr[root], model.jnt_dofadr[root] + 6),
            joint_qpos=model.jnt_qposadr[joint_ids].copy(),
            joint_qvel=model.jnt_dofadr[joint_ids].copy(),
            actuators=np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINT_NAMES]),
            joint_ids=joint_ids,
            tracked_body_ids=np.array([body(n) for n in TRACKED_BODIES]),
            foot_body_ids=np.array([body(n) for n in FOOT_BODIES]),
            body_pos=np.stack([sensor_slice(f"{n}_pos", 3) for n in TRACKED_BODIES]),
            body_quat=np.stack([sensor_slice(f"{n}_quat", 4) for n in TRACKED_BODIES]),
            body_linvel=np.stack([sensor_slice(f"{n}_linvel", 3) for n in TRACKED_BODIES]),
            body_angvel=np.stack([sensor_slice(f"{n}_angvel", 3) for n in TRACKED_BODIES]),
            contact_force=np.stack([sensor_slice(f"{n}_contact", 3) for n in contact_names]),
            contact_body_names=contact_names,
        )


def _free_joint(model: mujoco.MjModel) -> int:
    free = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
    if len(free) != 1:
        raise ValueError(f"expected exactly one free joint for the floating base, found {len(free)}")
    return int(free[0])


def joint_limits(model: mujoco.MjModel) -> np.ndarray:
    """(29, 2) joint ranges in JOINT_NAMES order."""
    return model.jnt_range[G1Indices.from_model(model).joint_ids].copy()


__all__ = [
    "ActuatorGains", "G1Indices", "INTERACTION_BODIES", "INTERACTION_KEYS", "JOINT_NAMES", "TRACKED_BODIES",
    "actuator_gains", "build_g1_model", "build_g1_spec", "g1_data", "joint_limits", "standing_root_height",
]


def scale_pd_gains(model: mujoco.MjModel, kp_scale: np.ndarray | float, kd_scale: np.ndarray | float) -> None:
    """Scale the position actuators' stiffness and damping in place (domain randomization, stiff holds).

    A position actuator computes kp * ctrl - kp * q - kd * qdot: gainprm[0] = kp, biasprm[1:3] = (-kp, -kd).
    """
    kp_scale = np.broadcast_to(np.asarray(kp_scale, dtype=float), (model.nu,))
    kd_scale = np.broadcast_to(np.asarray(kd_scale, dtype=float), (model.nu,))
    model.actuator_gainprm[:, 0] *= kp_scale
    model.actuator_biasprm[:, 1] *= kp_scale
    model.actuator_biasprm[:, 2] *= kd_scale
