"""agents.viz: kinematic replay poses the clip exactly; the ghost, the targets and the front34 camera are drawn."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from support.tracking import turning_clip

from agents import viz
from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv

SIZE = (120, 160)
QUIET = dataclasses.replace(TrackingEnvConfig(), reset_noise=ResetNoiseConfig(scale=0.0), render_size=SIZE)


@pytest.fixture(scope="module")
def clip():
    return turning_clip(frames=60)


@pytest.fixture()
def env(clip):
    env = G1InteractiveTrackingEnv(QUIET, motions=[clip])
    env.reset(seed=0, options={"clip": 0, "start_frame": 10})
    yield env
    env.close()


def test_replay_sets_qpos_exactly_from_the_clip(env, clip):
    model, data, indices = env.model, mujoco.MjData(env.model), env.core.indices
    pelvis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    seen = []
    for t in viz.replay(model, data, clip, indices):
        np.testing.assert_array_equal(data.qpos[indices.root_qpos[:3]], clip.root_pos[t])
        np.testing.assert_array_equal(data.qpos[indices.root_qpos[3:]], clip.root_quat[t])
        np.testing.assert_array_equal(data.qpos[indices.joint_qpos], clip.joint_pos[t])
        np.testing.assert_allclose(data.xpos[pelvis], clip.root_pos[t], atol=1e-12)  # the kinematics ran
        assert data.time == 0.0  # no physics step
        seen.append(t)
    assert seen == list(range(clip.num_frames))
    assert len(list(viz.replay(model, data, clip, indices, frames=5))) == 5


def _displace_robot(env, dx: float) -> None:
    """Move the simulated robot away from its reference, so that the ghost stands apart from it."""
    env.data.qpos[env.core.indices.root_qpos[0]] += dx
    mujoco.mj_forward(env.model, env.data)


def test_ghost_adds_translucent_robot_pixels(env):
    _displace_robot(env, 0.8)
    frames = {}
    for name, kwargs in {"none": dict(ghost=False), "ghost": dict(ghost_alpha=viz.GHOST_ALPHA),
                         "opaque": dict(ghost_alpha=1.0)}.items():
        renderer = viz.EpisodeRenderer(env, labels=False, **kwargs)
        frames[name] = renderer().astype(np.int32)
        renderer.close()
    changed = np.any(frames["ghost"] != frames["none"], axis=-1)
    assert changed.sum() > 200  # a robot's worth of pixels at 120x160
    assert np.any(frames["ghost"] != frames["opaque"])
    # Where the ghost stands, the translucent one lets the scene behind show through.
    opaque_change = np.abs(frames["opaque"] - frames["none"]).sum(-1)[changed].mean()
    ghost_change = np.abs(frames["ghost"] - frames["none"]).sum(-1)[changed].mean()
    assert ghost_change < 0.8 * opaque_change


def test_ghost_draws_the_robot_only(env):
    mask = viz.robot_geom_mask(env.model)
    floor = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, g1.FLOOR_GEOM)
    assert not mask[floor] and mask.sum() == env.model.ngeom - 1
    ghost = viz.Ghost(env.model)
    scene = mujoco.MjvScene(env.model, maxgeom=1000)
    ghost.add(scene, env.data.qpos)
    assert scene.ngeom == mask.sum()
    assert all(scene.geoms[i].rgba[3] == pytest.approx(viz.GHOST_ALPHA) for i in range(scene.ngeom))
    assert env.model.geom_group[floor] != viz.HIDDEN_GROUP  # the env's own model is untouched


def test_targets_are_colour_coded_and_labelled(env):
    assert tuple(viz.TARGET_STYLES) == g1.INTERACTION_KEYS
    assert len({style.rgba for style in viz.TARGET_STYLES.values()}) == len(viz.TARGET_STYLES)
    scene = mujoco.MjvScene(env.model, maxgeom=100)
    viz.add_targets(scene, np.arange(15.0).reshape(5, 3))
    assert [scene.geoms[i].label for i in range(5)] == [s.label for s in viz.TARGET_STYLES.values()]
    np.testing.assert_allclose(scene.geoms[2].pos, [6.0, 7.0, 8.0])
    labelled, plain = (viz.EpisodeRenderer(env, labels=flag) for flag in (True, False))
    assert np.any(labelled() != plain())
    labelled.close()
    plain.close()


def test_front34_camera_looks_from_front_left_above(env):
    renderer = viz.EpisodeRenderer(env, camera="front34")
    renderer()
    pelvis = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    eye = np.array(renderer.renderer.scene.camera[0].pos)
    rotation = env.data.xmat[pelvis].reshape(3, 3)
    heading = np.arctan2(rotation[1, 0], rotation[0, 0])
    forward, left = np.array([np.cos(heading), np.sin(heading)]), np.array([-np.sin(heading), np.cos(heading)])
    offset = eye - env.data.xpos[pelvis]
    assert offset[:2] @ forward > 0.5 and offset[:2] @ left > 0.5 and offset[2] > 0.3
    # It follows the robot: moved 1 m, the camera moves with it.
    _displace_robot(env, 1.0)
    renderer()
    moved = np.array(renderer.renderer.scene.camera[0].pos)
    np.testing.assert_allclose(moved - eye, [1.0, 0.0, 0.0], atol=1e-6)
    renderer.close()


def test_unknown_camera_is_refused(env):
    with pytest.raises(ValueError, match="front34"):
        viz.FrameRenderer(env.model, *SIZE, camera="overhead")
