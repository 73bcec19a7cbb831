"""Scenes in the tracking environment: props placed per sub-environment at reset without recompiling,
and the physics of interacting with them under scripted PD poses (no trained policy)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from support.scenes import (
    GRAVITY,
    SEAT_HEIGHT,
    body_ids,
    force_between,
    lowest_point,
    robot_body_ids,
    seated_pose,
    sofa,
    still_clip,
    with_joints,
)
from support.tracking import standing_clip

import zerowbc_envs
from zerowbc_envs.robots import g1, g1_data
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.scene.pool import PARK_ORIGIN
from zerowbc_envs.scene.props import PropSpec
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, SceneConfig, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import TrackingCore
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

EXACT = TrackingEnvConfig(reset_noise=ResetNoiseConfig(scale=0.0))
SEAT_BODIES = ("pelvis", "left_hip_yaw_link", "right_hip_yaw_link")


@pytest.fixture(scope="module")
def plain_model():
    return g1.build_g1_model()


def _reset(core: TrackingCore, env: int, clip: int) -> None:
    core.reset_envs(np.array([env]), [np.random.default_rng(env)] * core.num_envs, start=(clip, 0))


def _slot(core: TrackingCore, kind: str, index: int = 0):
    return next(s for s, (k, j) in zip(core.scenes.layout.slots, core.scenes.pool.slots) if (k, j) == (kind, index))


def _seated_root_z(model, seat: float) -> float:
    """Pelvis height that puts the seated pose's pelvis and thighs 5 mm above a seat at ``seat``."""
    return seat + 0.005 + (1.0 - lowest_point(model, seated_pose(), SEAT_BODIES))


def test_a_library_without_scenes_keeps_the_empty_floor_model(plain_model):
    core = TrackingCore(TrackingEnvConfig(), 2, [standing_clip()])
    assert not core.scenes.active
    for field in ("nq", "nv", "nbody", "ngeom", "nsensor", "nsensordata", "nmocap"):
        assert getattr(core.model, field) == getattr(plain_model, field), field
    assert core.prop_contact_pairs.shape == (0, 2)
    _reset(core, 0, 0)
    assert core.physics.models[0] is core.physics.models[1] is core.physics.base_model  # no per-env copies


def test_bad_scene_input_is_refused_with_one_clear_error(plain_model):
    height = g1.standing_root_height(plain_model, g1_data.default_joint_pos())
    pose = g1_data.default_joint_pos()

    def clip(*props):
        return still_clip(pose, (0, 0, height), "bad", SceneSpec(props), frames=30)

    two_sofas = clip(sofa(-1.5), sofa(1.5))
    with pytest.raises(ValueError, match=r"clip 'bad'.* names 2 'sofa' props but the scene pool holds 1"):
        TrackingCore(dataclasses.replace(EXACT, scene=SceneConfig(pool={"sofa": 1})), 1, [two_sofas])
    assert TrackingCore(EXACT, 1, [two_sofas]).scenes.pool.counts == (("sofa", 2),)  # sized from the clips
    cases = [
        (clip(PropSpec("box", x=2.0), PropSpec("platform", x=2.0, size=(1, 1, 0.2))), r"props 0 \(box\) and 1 "
         r"\(platform\) overlap by"),
        (clip(PropSpec("box", x=2.0, mass=0.01)), "weighs 0.01 kg"),
        (clip(PropSpec("box", x=2.0, size=(0.3, 0.3, 0.01))), "0.01 m thin"),
    ]
    for bad, message in cases:
        with pytest.raises(ValueError, match=message) as error:
            TrackingCore(EXACT, 1, [bad])
        assert "\n" not in str(error.value)
    with pytest.raises(ValueError, match="'tail_link', which is not a body of the robot"):
        TrackingCore(dataclasses.replace(EXACT, scene=SceneConfig(allowed_contacts={"sofa": ("tail_link",)})), 1,
                     [two_sofas])
    with pytest.raises(ValueError, match="unknown prop kind"):
        SceneConfig(pool={"table": 1})
    assert TrackingCore(dataclasses.replace(EXACT, scene=SceneConfig(enabled=False)), 1, [two_sofas]).scenes.pool \
        .is_empty


def test_vector_env_places_each_sub_envs_props_and_changes_them_at_reset_without_recompiling(plain_model,
                                                                                           monkeypatch):
    """Three sub-environments, three scenes; the robot stands on each platform at its height. At the
    next reset the scenes rotate: same model objects, nothing compiled, props moved and resized."""
    pose = g1_data.default_joint_pos()
    standing = g1.standing_root_height(plain_model, pose)

    def on_platform(name, height, side, *others):
        scene = SceneSpec((PropSpec("platform", size=(side, side, height), color="green"), *others))
        return still_clip(pose, (0.0, 0.0, standing + height), name, scene, frames=100)

    clips = [on_platform("low", 0.20, 1.0, PropSpec("box", x=1.5, y=0.5)),
             on_platform("high", 0.35, 1.6, sofa(-1.8)),
             standing_clip(name="floor")]
    env = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       config=EXACT, motions=clips).unwrapped
    assert isinstance(env, G1InteractiveTrackingVectorEnv)
    core = env.core
    models = list(core.physics.models)
    assert len({id(m) for m in models}) == 3 and core.physics.base_model not in models
    for model in models:
        g1.scale_pd_gains(model, 8.0, np.sqrt(8.0))  # stiff enough to stand on PD alone (tests/robots)
    compiles = []
    original = mujoco.MjSpec.compile
    monkeypatch.setattr(mujoco.MjSpec, "compile", lambda self, *a, **k: compiles.append(1) or original(self, *a, **k))
    platform, box, couch = _slot(core, "platform"), _slot(core, "box"), _slot(core, "sofa")
    heights = {0: 0.20, 1: 0.35, 2: 0.0}
    for assignment in ((0, 1, 2), (1, 2, 0)):
        for env_id, clip in enumerate(assignment):
            _reset(core, env_id, clip)
        for _ in range(50):  # 1 s holding the pose
            core.step(core.feedforward_action())
        for env_id, clip in enumerate(assignment):
            model, data = core.physics.models[env_id], core.physics.datas[env_id]
            assert model is models[env_id]
            top = data.geom_xpos[platform.geoms[mujoco.mjtGeom.mjGEOM_BOX][0]]
            if clip == 2:
                assert data.mocap_pos[platform.mocap][2] == PARK_ORIGIN[2] and model.body_contype[platform.body] == 0
            else:
                side = clips[clip].scene.props[0].size[0]
                np.testing.assert_allclose(model.geom_size[platform.geoms[mujoco.mjtGeom.mjGEOM_BOX][0]],
                                           (side / 2, side / 2, heights[clip] / 2))
                assert top[2] == pytest.approx(heights[clip] / 2)
            box_z = data.qpos[box.qpos + 2]
            assert box_z == (pytest.approx(0.2, abs=0.002) if clip == 0 else PARK_ORIGIN[2])
            assert (data.mocap_pos[couch.mocap][0] == -1.8) == (clip == 1)
            pelvis = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")]
            assert pelvis[2] == pytest.approx(standing + heights[clip], abs=0.02), (env_id, clip)
            feet = [g for g in range(model.ngeom) if model.geom_bodyid[g] in body_ids(model, g1.FOOT_BODIES)
                    and model.geom_contype[g]]
            soles = data.geom_xpos[feet, 2] - model.geom_size[feet, 0]
            assert soles.min() == pytest.approx(heights[clip], abs=0.005)
    assert compiles == []
    env.close()


def test_seated_pose_holds_its_weight_on_the_sofa_seat(plain_model):
    """Seated (hips -1.6, knees 1.5 rad) just above a 0.42 m seat, PD holding the pose for 2 s."""
    root_z = _seated_root_z(plain_model, SEAT_HEIGHT)
    # Sofa frame: seat block from 0.25 m behind its centre to its front edge 0.45 m ahead; the
    # pelvis sits 0.17 m ahead of the centre so that the shins hang in front of the seat.
    clip = still_clip(seated_pose(), (0.0, 0.0, root_z), "sit", SceneSpec((sofa(-0.17),)))
    core = TrackingCore(EXACT, 1, [clip])
    _reset(core, 0, 0)
    model, data = core.physics.models[0], core.physics.datas[0]
    pelvis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    heights, penalties = [], []
    for _ in range(100):
        result = core.step(core.feedforward_action())
        heights.append(data.xpos[pelvis][2])
        penalties.append(result.reward_terms["undesired_contacts"][0])
    mujoco.mj_forward(model, data)  # contact forces of the current contacts
    robot = robot_body_ids(model)
    weight = GRAVITY * sum(model.body_mass[b] for b in robot)
    seat = force_between(model, data, on=robot, by={_slot(core, "sofa").body})
    assert seat[2] > 0.5 * weight
    assert np.max(np.abs(np.array(heights) - root_z)) < 0.03
    assert not result.terminated[0]
    assert max(penalties) == 0.0  # sitting on the seat is the task, not an undesired contact


def test_kicked_ball_rolls_more_than_a_metre(plain_model):
    """The pelvis held in place (kinematic root), the right leg PD-driven from 0.6 rad behind to 1.2 rad
    ahead swings through a football placed in front of its toe."""
    def kick_pose(hip: float) -> np.ndarray:
        q = g1_data.default_joint_pos().copy()
        for joint, angle in (("right_hip_pitch", hip), ("right_knee", 0.1), ("right_ankle_pitch", 0.0)):
            q[g1.JOINT_NAMES.index(f"{joint}_joint")] = angle
        return q

    root = np.array([0.0, 0.0, 0.80, 1.0, 0.0, 0.0, 0.0])
    data0 = mujoco.MjData(plain_model)
    idx = g1.G1Indices.from_model(plain_model)
    data0.qpos[idx.root_qpos], data0.qpos[idx.joint_qpos] = root, kick_pose(0.0)
    mujoco.mj_kinematics(plain_model, data0)
    toe = max((data0.geom_xpos[g] for g in range(plain_model.ngeom) if plain_model.geom_contype[g]
               and plain_model.geom_bodyid[g] in body_ids(plain_model, ("right_ankle_roll_link",))),
              key=lambda p: p[0])
    radius = 0.11
    ball = PropSpec("ball", x=float(toe[0]) + radius + 0.03, y=float(toe[1]), size=(2 * radius,) * 3)
    core = TrackingCore(EXACT, 1, [dataclasses.replace(standing_clip(name="kick"), scene=SceneSpec((ball,)))])
    _reset(core, 0, 0)
    model, data = core.physics.models[0], core.physics.datas[0]
    ix = core.indices
    data.qpos[ix.root_qpos], data.qpos[ix.joint_qpos], data.qvel[:] = root, kick_pose(0.6), 0.0
    data.ctrl[ix.actuators] = kick_pose(0.6)
    mujoco.mj_forward(model, data)
    body = _slot(core, "ball").body

    def hold(seconds: float) -> None:
        for _ in range(int(round(seconds / model.opt.timestep))):
            data.qpos[ix.root_qpos], data.qvel[ix.root_qvel] = root, 0.0
            mujoco.mj_step(model, data)

    hold(0.5)  # back-swing
    start = data.xpos[body].copy()
    data.ctrl[ix.actuators] = kick_pose(-1.2)
    hold(3.0)
    moved = data.xpos[body] - start
    assert np.linalg.norm(moved[:2]) >= 1.0 and moved[0] > 0.5
    assert data.xpos[body][2] == pytest.approx(radius, abs=0.003)  # back on the floor
    velocity = np.zeros(6)  # (angular, linear), world frame
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, velocity, 0)
    angular, linear = velocity[:3], velocity[3:]
    assert np.linalg.norm(linear[:2]) > 0.3  # still rolling
    slip = linear + np.cross(angular, [0.0, 0.0, -radius])  # velocity of the contact point
    assert np.linalg.norm(slip) < 0.05 * np.linalg.norm(linear)  # rolls, does not slide
    np.testing.assert_allclose(np.cross([0.0, 0.0, 1.0], linear)[:2] / radius, angular[:2], rtol=0.05)


def _undesired(core: TrackingCore, steps: int = 5) -> float:
    _reset(core, 0, 0)
    return max(core.step(core.feedforward_action()).reward_terms["undesired_contacts"][0] for _ in range(steps))


def _net_contact(core: TrackingCore, body: str) -> float:
    rows = core.indices.contact_force[core.indices.contact_body_names.index(body)]
    return float(np.linalg.norm(core.physics.datas[0].sensordata[rows]))


def test_pelvis_on_a_seat_is_allowed_but_on_the_floor_or_a_platform_is_penalized(plain_model):
    seated = seated_pose()
    root_z = _seated_root_z(plain_model, SEAT_HEIGHT)
    sofa_clip = still_clip(seated, (0.0, 0.0, root_z), "sofa", SceneSpec((sofa(-0.17),)), frames=30)
    # A platform the shape of the sofa's seat block: the same contacts, but not a seat.
    block = PropSpec("platform", x=-0.07, size=(0.7, 1.8, SEAT_HEIGHT))
    block_clip = still_clip(seated, (0.0, 0.0, root_z), "block", SceneSpec((block,)), frames=30)
    # Sitting on the floor with the legs stretched out, in an empty scene and in a sofa scene.
    floor_pose = with_joints(hip_pitch=-1.6, knee=0.0)
    floor_z = 0.003 + 1.0 - lowest_point(plain_model, floor_pose, SEAT_BODIES)
    floor_clip = still_clip(floor_pose, (0.0, 0.0, floor_z), "floor", frames=30)
    floor_sofa_clip = dataclasses.replace(floor_clip, name="floor_sofa", scene=SceneSpec((sofa(-2.0),)))

    core = TrackingCore(EXACT, 1, [sofa_clip])
    assert _undesired(core) == 0.0 and _net_contact(core, "pelvis") > 1.0  # touching, and allowed
    core = TrackingCore(EXACT, 1, [block_clip])
    assert _undesired(core) >= 1.0 and _net_contact(core, "pelvis") > 1.0
    for clip in (floor_clip, floor_sofa_clip):
        core = TrackingCore(EXACT, 1, [clip])
        assert _undesired(core) >= 1.0 and _net_contact(core, "pelvis") > 1.0


def test_forearm_on_a_box_is_allowed_but_on_a_platform_is_penalized(plain_model):
    """The left arm held out at shoulder height rests its elbow and wrist links on a box's top; the
    same contact on a platform of the same shape counts as undesired."""
    pose = g1_data.default_joint_pos().copy()
    for joint, angle in (("left_shoulder_roll", 1.3), ("left_elbow", 0.0), ("left_shoulder_pitch", 0.0)):
        pose[g1.JOINT_NAMES.index(f"{joint}_joint")] = angle
    standing = g1.standing_root_height(plain_model, pose)
    forearm = ("left_elbow_link", "left_wrist_pitch_link", "left_wrist_yaw_link")
    top = lowest_point(plain_model, pose, forearm, root_z=standing) - 0.002
    shape = dict(x=0.23, y=0.35, size=(0.3, 0.2, top))  # starts 8 cm ahead: under the forearm, not the upper arm
    results = {}
    for kind in ("box", "platform"):
        clip = still_clip(pose, (0.0, 0.0, standing), kind, SceneSpec((PropSpec(kind, **shape),)), frames=30)
        core = TrackingCore(EXACT, 1, [clip])
        results[kind] = _undesired(core, steps=3)
        assert _net_contact(core, "left_elbow_link") + _net_contact(core, "left_wrist_pitch_link") > 1.0
    assert results["box"] == 0.0 and results["platform"] >= 1.0


def test_vector_env_with_scenes_equals_single_envs():
    pose = g1_data.default_joint_pos()
    clips = [dataclasses.replace(standing_clip(name="a"), scene=SceneSpec((PropSpec("ball", x=0.4, y=0.1,
                                                                                     size=(0.22,) * 3),))),
             dataclasses.replace(standing_clip(name="b"), scene=SceneSpec((sofa(-0.6), PropSpec("box", x=0.5)))),
             still_clip(pose, (0.0, 0.0, 0.76), "c", frames=60)]
    config = TrackingEnvConfig(episode_length_s=0.4)
    native = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                          config=config, motions=clips)
    reference = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=3, vectorization_mode="sync",
                             config=config, motions=clips)
    obs_a, _ = native.reset(seed=5)
    obs_b, _ = reference.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(45):  # 20-step episodes: the scenes change at the autoresets
        actions = rng.normal(0.0, 0.5, (3, 29)).astype(np.float32)
        obs_a, rew_a, term_a, trunc_a, _ = native.step(actions)
        obs_b, rew_b, term_b, trunc_b, _ = reference.step(actions)
        np.testing.assert_array_equal(obs_a["critic"], obs_b["critic"])
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(term_a | trunc_a, term_b | trunc_b)
    native.close()
    reference.close()


def test_a_scene_with_parked_props_still_renders_the_robot():
    # Parked props lie far away; the model's extent once grew with them and the near clip plane
    # (0.01 x extent, 5 m) hid everything close to the camera, the robot included.
    clip = still_clip(g1_data.default_joint_pos(), (0.0, 0.0, 0.79), "stand", SceneSpec(props=(sofa(2.0),)))
    config = dataclasses.replace(EXACT, render_size=(120, 160))
    env = gym.make("ZeroWBC/G1InteractiveTracking-v0", config=config, motions=[clip], render_mode="rgb_array")
    env.reset(seed=0)
    model = env.unwrapped.core.physics.models[0]
    assert model.stat.extent < 10.0
    seg = env.unwrapped.render_camera("tracking", segmentation=True)
    geoms = seg[..., 0][seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)]
    robot = robot_body_ids(model)
    assert np.isin(model.geom_bodyid[geoms], list(robot)).sum() > 200  # the robot fills a few hundred pixels
    env.close()
