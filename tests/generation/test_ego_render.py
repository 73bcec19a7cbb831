"""Chest camera, egocentric rendering with segmentation, staged scenes, the third-person preview."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from generation.data.camera import HEIGHT_VARIATION, PITCH_VARIATION, ChestCamera, nominal_chest_camera, project
from generation.data.preview import render_third_person
from generation.data.procedural import generate
from generation.data.render import EgoRenderer
from generation.data.scene import TASKS, Pose2D, Scene, sample_scene
from generation.data.scene_props import (
    MARKER_SIZE,
    express,
    footprint_radius,
    place,
    stage,
    staged_from_dict,
    staged_to_dict,
)
from generation.smpl.motion import forward_kinematics
from zerowbc_envs.scene.layout import EGO_CAMERA, SceneSpec, build_scene_model
from zerowbc_envs.scene.props import PropSpec

SIZE = (96, 128)


@pytest.fixture(scope="module")
def renderer():
    r = EgoRenderer(SIZE)
    yield r
    r.close()


def test_nominal_camera_is_the_g1_chest_camera_standing():
    camera = nominal_chest_camera()
    assert 0.95 < camera.height < 1.05  # 1.04 m in the zero pose, a little lower with the knees bent
    assert math.degrees(camera.pitch) == pytest.approx(20.0, abs=1.0)
    assert 0.0 < camera.forward < 0.15 and camera.fovy == 70.0


def test_camera_variation_spans_the_papers_range():
    nominal = nominal_chest_camera()
    rng = np.random.default_rng(0)
    draws = [nominal.sample(rng) for _ in range(400)]
    dh = np.array([c.height - nominal.height for c in draws])
    dp = np.array([c.pitch - nominal.pitch for c in draws])
    assert np.all(np.abs(dh) <= HEIGHT_VARIATION) and np.ptp(dh) > 1.8 * HEIGHT_VARIATION
    assert np.all(np.abs(dp) <= PITCH_VARIATION) and np.ptp(dp) > 1.8 * PITCH_VARIATION


def test_projection_matches_the_rendered_segmentation(renderer):
    camera = ChestCamera(height=1.0, forward=0.08, pitch=math.radians(20.0))
    pos, quat = camera.world_pose(0.3, -0.2, 0.4)
    look = 2.5 * np.array([math.cos(0.4), math.sin(0.4), 0.0])
    centre_on_axis = pos + look - np.array([0, 0, 2.5 * math.tan(camera.pitch)])
    pixel, depth = project(centre_on_axis[None], pos, quat, SIZE, camera.fovy)
    assert depth[0] > 0 and np.allclose(pixel[0], (SIZE[1] / 2, SIZE[0] / 2), atol=1e-6)
    ball = PropSpec("ball", x=float(pos[0] + 2.2), y=float(pos[1] + 0.6), size=(0.3, 0.3, 0.3), color="red")
    view = renderer.render(SceneSpec(props=(ball,)), pos, quat, camera.fovy, segmentation=True)
    ys, xs = np.nonzero(view.segmentation == 0)
    assert len(xs) > 20
    pixel, _ = project(np.array([[ball.x, ball.y, 0.15]]), pos, quat, SIZE, camera.fovy)
    assert np.hypot(xs.mean() + 0.5 - pixel[0, 0], ys.mean() + 0.5 - pixel[0, 1]) < 1.0


def _scenes(seed: int, n: int = 4):
    rng = np.random.default_rng(seed)
    camera = nominal_chest_camera()
    out = []
    for task in ("sit", "carry_box", "kick_ball", "navigate", "idle")[:n]:
        scene = sample_scene(task, rng)
        staged = stage(scene, rng, distractors=3)
        out.append((staged.spec, *camera.sample(rng).world_pose(scene.start.x, scene.start.y, scene.start.yaw)))
    return out


def test_shared_context_renders_like_mujoco_renderer(renderer):
    for spec, pos, quat in _scenes(1, 3):
        mine = renderer.render(spec, pos, quat, 70.0, segmentation=True)
        model = build_scene_model(spec, SIZE)
        model.vis.quality.offsamples = 0
        cam = model.camera(EGO_CAMERA).id
        model.cam_pos[cam], model.cam_quat[cam] = pos, quat
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, *SIZE) as reference:
            reference.update_scene(data, camera=EGO_CAMERA)
            theirs = reference.render()
            reference.enable_segmentation_rendering()
            reference.update_scene(data, camera=EGO_CAMERA)
            ids = reference.render()[..., 0]
        assert np.abs(mine.rgb.astype(int) - theirs).max() <= 2  # the floor texture's offset follows the camera
        # Their segmentation (geom ids, room included) names the same prop at every pixel.
        bodies = np.where(ids >= 0, model.geom_bodyid[np.maximum(ids, 0)], -1)
        names = [model.body(b).name if b >= 0 else "" for b in range(model.nbody)]
        prop = np.array([spec.body_names().index(n) if n in spec.body_names() else -1 for n in names] + [-1])
        assert np.array_equal(prop[bodies], mine.segmentation)


def test_an_image_does_not_depend_on_the_scene_rendered_before(renderer):
    first, second = _scenes(2), _scenes(3)
    alone = [renderer.render(spec, pos, quat, 70.0).rgb for spec, pos, quat in first]
    for spec, pos, quat in second:
        renderer.render(spec, pos, quat, 70.0, segmentation=True)
    again = [renderer.render(spec, pos, quat, 70.0).rgb for spec, pos, quat in reversed(first)][::-1]
    assert all(np.array_equal(a, b) for a, b in zip(alone, again, strict=True))


def test_third_person_preview_draws_the_skeleton():
    rng = np.random.default_rng(4)
    scene = sample_scene("sit", rng)
    staged = stage(scene, rng)
    motion = generate(scene, rng)
    r = EgoRenderer((120, 160))
    try:
        with_body = render_third_person(r, staged, motion, nominal_chest_camera())
        motion.trans = motion.trans + np.array([0.0, 0.0, 50.0])  # the body far out of view
        without = render_third_person(r, staged, motion)
    finally:
        r.close()
    assert with_body.shape == (120, 160, 3) and with_body.std() > 10
    assert np.mean(np.any(with_body != without, axis=-1)) > 0.01


# ---------------------------------------------------------------------------- staged scenes
def test_frames_and_json_round_trip():
    rng = np.random.default_rng(5)
    for task in ("carry_box", "navigate", "avoid_obstacle"):
        staged = stage(sample_scene(task, rng), rng, distractors=2)
        origin = Pose2D(0.7, -1.2, 2.9)
        back = place(express(staged, origin), origin)
        for a, b in zip(staged.spec.props, back.spec.props, strict=True):
            assert np.allclose((a.x, a.y, math.cos(a.yaw), math.sin(a.yaw)), (b.x, b.y, math.cos(b.yaw), math.sin(b.yaw)))
        assert np.allclose(back.scene.target_xy, staged.scene.target_xy)
        assert staged_from_dict(json.loads(json.dumps(staged_to_dict(staged)))) == staged
        local = express(staged, staged.scene.start)
        assert np.allclose(local.scene.start.xy, 0.0, atol=1e-12) and abs(local.scene.start.yaw) < 1e-12


def test_markers_and_distractors():
    rng = np.random.default_rng(6)
    for _ in range(20):
        scene = sample_scene("carry_box", rng)
        staged = stage(scene, rng, distractors=3)
        marker = staged.spec.props[staged.index("marker")]
        assert marker.kind == "marker" and marker.size == MARKER_SIZE and marker.color == scene.target_color
        assert np.allclose((marker.x, marker.y), scene.target_xy)
        for prop, role in zip(staged.spec.props, staged.roles, strict=True):
            if role == "distractor":
                assert prop.kind not in ("chair", "box") and prop.color not in (scene.color, scene.target_color)
    no_marker = Scene("idle", Pose2D(0, 0, 0))
    assert stage(no_marker, rng).roles == ()


@pytest.mark.parametrize("task", [t for t in TASKS if t != "idle"])
def test_procedural_motions_never_walk_through_distractors(task):
    rng = np.random.default_rng(11)
    for _ in range(3):
        scene = sample_scene(task, rng)
        staged = stage(scene, rng, distractors=3)
        joints, _ = forward_kinematics(generate(scene, rng))
        xy = joints[..., :2].reshape(-1, 2)
        for prop, role in zip(staged.spec.props, staged.roles, strict=True):
            if role != "distractor":
                continue
            closest = np.min(np.hypot(xy[:, 0] - prop.x, xy[:, 1] - prop.y)) - footprint_radius(prop)
            assert closest > 0.1, f"{task}: a joint passes {closest:.2f} m from a {prop.kind}"
