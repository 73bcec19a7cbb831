"""SMPL / joint-position -> G1 retargeting: kinematic consistency, accuracy, ground contact, g_inter, CLI.

The human motions are built here from the neutral skeleton: flat feet planted during stance by
analytic (sagittal, two-link) leg angles, so a correct retargeting has nothing to skate on.
"""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from generation.retarget import mapping
from generation.retarget.cli import main as cli_main
from generation.retarget.human import RetargetError, estimate_orientations
from generation.retarget.ik import Retargeter, clean_contacts
from generation.retarget.mapping import INTERACTION_KEYS, RetargetConfig
from generation.retarget.report import format_markdown, quality_report
from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP, JointMotion, SMPLMotion, forward_kinematics, rotate_world
from zerowbc_envs.motion.clip import MotionClip, unpack_g_inter
from zerowbc_envs.motion.kinematics import clip_body_states, default_model
from zerowbc_envs.robots.g1 import FOOT_BODIES, INTERACTION_BODIES, TRACKED_BODIES, G1Indices
from zerowbc_envs.utils import rotations as rot

ANKLE_HEIGHT = 0.077  # neutral flat-foot ankle height above the sole (y = 0 in the Y-up motions)


# ---------------------------------------------------------------------------- synthetic human motions
def _smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def _axis_angle(axis, angle):
    angle = np.asarray(angle, dtype=float)
    v = np.zeros(angle.shape + (3,))
    v[..., axis] = angle
    return v


def _compose(a, b):
    return rot.quat_to_axis_angle(rot.quat_mul(rot.axis_angle_to_quat(a), rot.axis_angle_to_quat(b)))


def _leg_angles(hip, ankle, knee_j, ankle_j):
    """Hip and knee flexion (about the body's left axis) placing the ankle at ``ankle`` from ``hip``."""
    a, b = skeleton.REST_OFFSETS[knee_j][1:], skeleton.REST_OFFSETS[ankle_j][1:]  # (y, z) of thigh and shin
    d = (ankle - hip)[:, 1:]
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    phia, phib = np.arctan2(a[1], a[0]), np.arctan2(b[1], b[0])
    dist = np.minimum(np.linalg.norm(d, axis=-1), la + lb - 1e-6)
    gamma = np.arccos(np.clip((dist**2 - la**2 - lb**2) / (2 * la * lb), -1.0, 1.0))
    v = np.stack((a[0] + lb * np.cos(phia + gamma), a[1] + lb * np.sin(phia + gamma)), axis=-1)
    return np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(v[:, 1], v[:, 0]), gamma - (phib - phia)


def _smpl(fps, pelvis, ankles, arm_raise, arm_swing, elbow, name, text):
    """Y-up SMPL motion from a pelvis path (no rotation), ankle paths (2, T, 3) and arm angles (T,)."""
    t, off = len(pelvis), skeleton.REST_OFFSETS
    pose = np.zeros((t, skeleton.NUM_POSED_JOINTS, 3))
    for side, (hip_j, knee_j, ankle_j) in enumerate(((1, 4, 7), (2, 5, 8))):
        target = ankles[side].copy()
        target[:, 0] = pelvis[:, 0] + off[hip_j, 0] + off[knee_j, 0] + off[ankle_j, 0]  # legs stay sagittal
        hip, knee = _leg_angles(pelvis + off[hip_j], target, knee_j, ankle_j)
        pose[:, hip_j], pose[:, knee_j] = _axis_angle(0, hip), _axis_angle(0, knee)
        pose[:, ankle_j] = _axis_angle(0, -(hip + knee))  # flat foot
    for sign, shoulder, elbow_j in ((1.0, 16, 18), (-1.0, 17, 19)):
        pose[:, shoulder] = _compose(_axis_angle(0, sign * arm_swing), _axis_angle(2, sign * arm_raise))
        pose[:, elbow_j] = _axis_angle(1, -sign * elbow)
    pose[:, 3] = _axis_angle(0, np.full(t, 0.05))
    return SMPLMotion(fps=fps, pose=pose.reshape(t, -1), trans=pelvis - off[0], up_axis="y", name=name, text=text,
                      source="test")


def walk(duration=4.0, fps=30.0, speed=0.8, step=0.5, swing_time=0.38, lift=0.08):
    t = np.arange(int(round(duration * fps)) + 1) / fps
    pelvis = np.stack((np.zeros_like(t), np.full_like(t, ANKLE_HEIGHT + 0.8), speed * t), axis=-1)
    stance = 2 * step - swing_time
    ankles = np.zeros((2, len(t), 3))
    ankles[:, :, 1] = ANKLE_HEIGHT
    for side, phase in enumerate((0.0, step)):
        for land in phase + 2 * step * np.arange(-2, int(duration / (2 * step)) + 3):
            x = speed * (land + stance / 2) + skeleton.REST_OFFSETS[1 + side, 2]  # under the hip at mid-stance
            ankles[side, (t >= land) & (t < land + stance), 2] = x
            swing = (t >= land + stance) & (t < land + 2 * step)
            s = (t[swing] - land - stance) / swing_time
            ankles[side, swing, 2] = x + 2 * step * speed * _smooth(s)
            ankles[side, swing, 1] += lift * 64 * s**3 * (1 - s) ** 3
    return _smpl(fps, pelvis, ankles, np.full_like(t, -1.3), 0.35 * np.sin(np.pi * t / step), np.full_like(t, 0.35),
                 "walk", "walk forward")


def squat_reach(duration=5.0, fps=30.0, depth=0.25):
    t = np.arange(int(round(duration * fps)) + 1) / fps
    u = _smooth((t - 0.5) / 1.5) - _smooth((t - 3.0) / 1.5)
    pelvis = np.stack((np.zeros_like(t), ANKLE_HEIGHT + 0.84 - depth * u, -0.06 * u), axis=-1)
    ankles = np.zeros((2, len(t), 3))
    ankles[:, :, 1] = ANKLE_HEIGHT
    ankles[:, :, 2] = skeleton.REST_OFFSETS[1:3, 2].mean()
    return _smpl(fps, pelvis, ankles, -1.3 + 2.7 * u, 0.3 * u, 0.3 + 0.2 * u, "squat_reach",
                 "squat down while raising both arms overhead")


def jump(duration=3.0, fps=30.0, height=0.12, flight=0.3):
    t = np.arange(int(round(duration * fps)) + 1) / fps
    crouch = _smooth((t - 0.3) / 0.5) - _smooth((t - 1.0) / 0.2)
    s = np.clip((t - 1.2) / flight, 0.0, 1.0)
    air = 4 * height * s * (1 - s)
    recover = _smooth((t - 1.2 - flight) / 0.15) - _smooth((t - 1.4 - flight) / 0.5)
    pelvis = np.stack((np.zeros_like(t), ANKLE_HEIGHT + 0.84 - 0.15 * crouch - 0.12 * recover + air,
                       np.zeros_like(t)), axis=-1)
    ankles = np.zeros((2, len(t), 3))
    ankles[:, :, 1] = ANKLE_HEIGHT + air
    ankles[:, :, 2] = skeleton.REST_OFFSETS[1:3, 2].mean()
    return _smpl(fps, pelvis, ankles, np.full_like(t, -1.2), -0.8 * crouch + 0.6 * (air > 0), np.full_like(t, 0.4),
                 "jump", "jump in place")


# ---------------------------------------------------------------------------- fixtures and checks
@pytest.fixture(scope="module")
def retargeter():
    return Retargeter()


@pytest.fixture(scope="module")
def results(retargeter):
    """Retargetings of the SMPL motions and of the walk as joint positions only."""
    out = {name: retargeter.retarget(make()) for name, make in (("walk", walk), ("squat_reach", squat_reach),
                                                                ("jump", jump))}
    out["walk_joints"] = retargeter.retarget(JointMotion.from_smpl(walk()))
    return out


def lowest_foot_points(clip: MotionClip) -> np.ndarray:
    """(T, 2) lowest point of each foot's colliding geoms, by MuJoCo kinematics of the clip (independent of report)."""
    model = default_model()
    idx = G1Indices.from_model(model)
    data = mujoco.MjData(model)
    geoms = [[g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_contype[g]]
             for body in idx.foot_body_ids]
    out = np.empty((clip.num_frames, 2))
    for k in range(clip.num_frames):
        data.qpos[idx.root_qpos] = (*clip.root_pos[k], *clip.root_quat[k])
        data.qpos[idx.joint_qpos] = clip.joint_pos[k]
        mujoco.mj_kinematics(model, data)
        for f in range(2):
            out[k, f] = min(data.geom_xpos[g, 2] - model.geom_size[g, 0] for g in geoms[f])
    return out


def contact_runs(mask):
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2], edges[1::2] - 1, strict=True))


# ---------------------------------------------------------------------------- mapping
def test_scale_factors_reproduce_g1_segments_and_neutral_height():
    model = default_model()
    calibration = mapping.calibrate(model)
    factors = calibration.scale_factors
    assert 1.5 < factors["left_hip"] < 1.6 and 0.78 < factors["left_knee"] < 0.83
    assert 0.6 < factors["left_shoulder"] < 0.7 and 0.7 < factors["left_wrist"] < 0.76
    assert calibration.ankle_height == pytest.approx(0.035, abs=1e-9)  # spheres 3.5 cm below the ankle
    rest = mapping.smpl_rest_positions()
    assert mapping.human_height(rest[None]) == pytest.approx(mapping.neutral_height())
    assert mapping.human_height(1.1 * rest[None]) == pytest.approx(1.1 * mapping.neutral_height())
    assert 1.55 < mapping.neutral_height() < 1.75


def test_t_pose_asks_for_the_g1_matching_pose():
    """The SMPL rest pose, through the orientation offsets, gives the G1 matching-pose body frames."""
    model = default_model()
    calibration = mapping.calibrate(model)
    data = mujoco.MjData(model)
    idx = G1Indices.from_model(model)
    data.qpos[idx.root_qpos] = (0, 0, 0, 1, 0, 0, 0)
    data.qpos[idx.joint_qpos] = mapping.g1_matching_pose()
    mujoco.mj_kinematics(model, data)
    rest_orientation = Y_UP_TO_Z_UP  # every SMPL joint's world orientation in the Z-up T-pose
    for c in mapping.CORRESPONDENCE:
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, c.orientation_body)
        target = rest_orientation @ calibration.orientation_offsets[c.key]
        np.testing.assert_allclose(target, data.xmat[body].reshape(3, 3), atol=1e-9)
    # Estimated orientations (joint positions only) reproduce the rest orientations in the T-pose.
    quats = estimate_orientations(mapping.smpl_rest_positions()[None])
    for q in quats.values():
        np.testing.assert_allclose(rot.quat_to_matrix(q[0]), rest_orientation, atol=1e-9)


def test_config_is_validated():
    with pytest.raises(ValueError, match="unknown keys"):
        RetargetConfig(scale_factors={"tail": 1.0})
    with pytest.raises(ValueError, match="weights lacks"):
        RetargetConfig(weights={})
    with pytest.raises(ValueError, match="max_iterations"):
        RetargetConfig(max_iterations=0)
    with pytest.raises(ValueError, match="contact_speed"):
        RetargetConfig(contact_speed=-1.0)
    assert RetargetConfig(scale_factors={"left_wrist": 0.7}).scale_factors == {"left_wrist": 0.7}


def test_clean_contacts_fills_gaps_and_drops_blips():
    mask = np.array([1, 1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 0, 0, 1, 1, 1, 1], dtype=bool)
    cleaned = clean_contacts(mask, min_frames=3, max_gap=1)
    expected = np.array([1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1], dtype=bool)
    np.testing.assert_array_equal(cleaned, expected)


# ---------------------------------------------------------------------------- the clips
def test_clip_is_50_fps_with_carried_metadata(results):
    clip = results["walk"].clip
    source = walk()
    assert clip.fps == 50.0
    assert clip.num_frames == int(round(source.duration * 50)) + 1
    assert (clip.name, clip.text, clip.source) == ("walk", "walk forward", "test")
    assert clip.body_names == TRACKED_BODIES


@pytest.mark.parametrize("name", ["walk", "squat_reach", "jump", "walk_joints"])
def test_body_positions_are_g1_forward_kinematics_to_1mm(results, name):
    clip = results[name].clip
    states = clip_body_states(clip, TRACKED_BODIES)
    assert np.abs(states.pos_w - clip.body_pos_w).max() < 1e-3
    # Independently: MuJoCo kinematics of the clip's own joint angles and root.
    model = default_model()
    idx = G1Indices.from_model(model)
    data = mujoco.MjData(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in TRACKED_BODIES]
    for k in range(0, clip.num_frames, 17):
        data.qpos[idx.root_qpos] = (*clip.root_pos[k], *clip.root_quat[k])
        data.qpos[idx.joint_qpos] = clip.joint_pos[k]
        mujoco.mj_kinematics(model, data)
        assert np.abs(data.xpos[ids] - clip.body_pos_w[k]).max() < 1e-3
    # Joint velocities are finite differences of the joint angles.
    np.testing.assert_allclose(clip.joint_vel, np.gradient(clip.joint_pos, 1 / clip.fps, axis=0), atol=1e-9)


@pytest.mark.parametrize("name", ["walk", "squat_reach", "jump", "walk_joints"])
def test_end_effectors_follow_the_scaled_human(results, name):
    result = results[name]
    clip, targets = result.clip, result.targets
    errors = []
    for key in ("left_wrist", "right_wrist", "left_foot", "right_foot"):
        body = mapping.BY_KEY[key].position_body
        errors.append(np.linalg.norm(clip.body_pos_w[:, clip.body_index(body)] - targets.key(key), axis=-1))
    errors = np.concatenate(errors)
    assert errors.mean() < 0.05
    assert result.report["ee_error_mean"] == pytest.approx(errors.mean())
    root = np.linalg.norm(clip.root_pos - targets.key("pelvis"), axis=-1)
    assert root.mean() < 0.03


@pytest.mark.parametrize("name", ["walk", "squat_reach", "jump", "walk_joints"])
def test_feet_neither_skate_nor_sink(results, name):
    result = results[name]
    clip = result.clip
    low = lowest_foot_points(clip)
    assert low.min() > -0.01  # never below the floor by more than 1 cm
    assert result.contacts.any(axis=0).all()  # both feet have contact phases
    for f, body in enumerate(FOOT_BODIES):
        xy = clip.body_pos_w[:, clip.body_index(body), :2]
        for a, b in contact_runs(result.contacts[:, f]):
            assert np.linalg.norm(xy[a:b + 1] - xy[a], axis=-1).max() < 0.02  # skating during contact
            assert np.abs(low[a:b + 1, f]).max() < 0.005  # the stance foot rests on the floor
    assert result.report["skate_max"] < 0.02
    assert result.report["penetration_max"] < 0.01


@pytest.mark.parametrize("name", ["walk", "squat_reach", "jump", "walk_joints"])
def test_joint_limits_are_respected(results, name):
    clip = results[name].clip
    model = default_model()
    lo, hi = model.jnt_range[G1Indices.from_model(model).joint_ids].T
    assert np.all(clip.joint_pos >= lo - 1e-9) and np.all(clip.joint_pos <= hi + 1e-9)
    assert results[name].report["joint_limit_violations"] == 0
    assert np.abs(clip.joint_vel).max() <= RetargetConfig().max_joint_speed * 1.01 + 1e-6


def test_g_inter_is_the_scaled_human_not_the_robot(results):
    result = results["walk"]
    clip, targets = result.clip, result.targets
    pos, vel, ang = unpack_g_inter(clip.g_inter)
    human = np.stack([targets.key(key) for key in INTERACTION_KEYS], axis=1)
    np.testing.assert_allclose(pos, human, atol=1e-12)
    np.testing.assert_allclose(vel, np.gradient(human, 1 / clip.fps, axis=0), atol=1e-9)
    np.testing.assert_allclose(ang, rot.angular_velocity_from_quats(targets.root_quat, 1 / clip.fps), atol=1e-12)
    robot = clip.body_pos_w[:, [clip.body_index(b) for b in INTERACTION_BODIES]]
    assert np.abs(pos - robot).max() > 1e-3  # the robot only approximates them (pinned feet, reach)
    # The human g_inter feet are the ankles on the G1's scale: a planted human ankle sits at the
    # G1's flat-foot ankle height and does not move.
    feet = pos[:, 3:]
    stance = result.contacts
    assert np.abs(feet[..., 2][stance] - 0.035).max() < 0.01


def test_heading_and_position_carry_over(retargeter):
    """A walk turned by 60 degrees and shifted gives the same robot motion, turned and shifted."""
    base = walk(duration=2.0)
    yaw = np.pi / 3
    turn = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    moved = rotate_world(base.to_z_up(), turn)
    moved = dataclasses.replace(moved, trans=moved.trans + np.array([1.5, -2.0, 0.0]))
    a, b = retargeter.retarget(base).clip, retargeter.retarget(moved).clip
    np.testing.assert_allclose(b.joint_pos, a.joint_pos, atol=2e-3)
    start = b.root_pos[0, :2] - a.root_pos[0, :2]
    np.testing.assert_allclose(b.root_pos[:, :2] - b.root_pos[:1, :2], (a.root_pos[:, :2] - a.root_pos[:1, :2])
                               @ turn[:2, :2].T, atol=2e-3)
    assert np.linalg.norm(start - np.array([1.5, -2.0])) < 0.05
    np.testing.assert_allclose(rot.yaw_of(b.root_quat) - rot.yaw_of(a.root_quat), yaw, atol=2e-3)


def test_joint_positions_alone_are_retargeted(results, retargeter):
    smpl, joints = results["walk"], results["walk_joints"]
    assert joints.report["input"] == "joints" and smpl.report["input"] == "smpl"
    assert joints.report["ee_error_mean"] < 0.05
    # Same walk, same robot motion within a few centimetres, same heading.
    assert np.abs(joints.clip.root_pos - smpl.clip.root_pos).max() < 0.03
    assert np.abs(rot.yaw_of(joints.clip.root_quat) - rot.yaw_of(smpl.clip.root_quat)).max() < 0.05
    # A HumanML3D-like input: 20 fps, a few millimetres of noise, no rotations.
    rng = np.random.default_rng(0)
    positions, _ = forward_kinematics(walk(duration=3.0, fps=20.0).to_z_up())
    noisy = JointMotion(fps=20.0, joints=positions + rng.normal(0.0, 0.003, positions.shape), name="hml",
                        text="a person walks")
    result = retargeter.retarget(noisy)
    assert result.clip.fps == 50.0 and result.clip.text == "a person walks"
    assert result.report["ee_error_mean"] < 0.05 and result.report["skate_max"] < 0.02
    assert lowest_foot_points(result.clip).min() > -0.01


def test_a_taller_human_is_scaled_by_height(results, retargeter):
    """Joint positions 10% larger (a 1.8 m person): the height estimate follows, the robot motion does not."""
    base = results["walk_joints"]
    tall = JointMotion.from_smpl(walk())
    tall = dataclasses.replace(tall, joints=1.1 * tall.joints, name="tall")
    result = retargeter.retarget(tall)
    assert result.report["human_height"] == pytest.approx(1.1 * base.report["human_height"])
    np.testing.assert_allclose(result.clip.joint_pos, base.clip.joint_pos, atol=1e-6)
    np.testing.assert_allclose(result.clip.root_pos, base.clip.root_pos, atol=1e-6)


def test_sunk_or_floating_human_still_stands_on_the_floor(retargeter):
    positions, _ = forward_kinematics(walk(duration=2.5).to_z_up())
    for offset in (-0.04, 0.06):  # the human's feet 4 cm below / 6 cm above the floor throughout
        motion = JointMotion(fps=30.0, joints=positions + np.array([0.0, 0.0, offset]), name=f"offset{offset}")
        result = retargeter.retarget(motion)
        low = lowest_foot_points(result.clip)
        assert low.min() > -0.01
        assert np.abs(low[result.contacts]).max() < 0.005
        assert result.report["skate_max"] < 0.02


def test_bad_motions_raise_clear_errors(retargeter):
    with pytest.raises(TypeError, match="cannot retarget"):
        retargeter.retarget(np.zeros((10, 22, 3)))
    collapsed = JointMotion(fps=30.0, joints=np.zeros((10, 22, 3)), name="collapsed")
    with pytest.raises(RetargetError, match="collapsed.*not a human skeleton"):
        retargeter.retarget(collapsed)


def test_clip_runs_in_the_tracking_env(results):
    from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv

    env = G1InteractiveTrackingEnv(motions=[results["walk"].clip, results["walk_joints"].clip])
    obs, info = env.reset(seed=0)
    assert info["clip_name"] in env.clip_names
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.reference_action())
        assert np.isfinite(reward)
    assert np.all(np.isfinite(obs["policy"]))
    env.close()


# ---------------------------------------------------------------------------- report and CLI
def test_quality_report_aggregates_and_formats(results):
    quality = quality_report(results.values())
    reports = [r.report for r in results.values()]
    assert quality["clips"] == 4 and quality["frames"] == sum(r["frames"] for r in reports)
    assert quality["ee_error_max"] == max(r["ee_error_max"] for r in reports)
    assert quality["skate_max"] == max(r["skate_max"] for r in reports)
    assert quality["joint_limit_violations"] == 0
    assert set(quality["by_input"]) == {"smpl", "joints"}
    assert min(r["ee_error_mean"] for r in reports) <= quality["ee_error_mean"] <= max(r["ee_error_mean"]
                                                                                       for r in reports)
    text = format_markdown(quality, failures={"bad.npz": "SMPLFormatError: broken"})
    assert "frames/s" in text and "| wrists |" in text and "bad.npz" in text
    json.dumps(quality)  # serializable


def test_cli_writes_clips_atomically_and_skips_a_corrupted_input(tmp_path, capsys):
    formats = pytest.importorskip("generation.smpl.formats")
    source, output = tmp_path / "in", tmp_path / "out"
    formats.save_smpl_motion(walk(duration=1.5), source / "walk.npz")
    formats.save_smpl_motion(jump(duration=2.0), source / "sub" / "jump.npz")
    (source / "broken.npz").write_bytes(b"PK\x03\x04 this is not a zip archive")
    status = cli_main([str(source), str(output), "--no-progress"])
    assert status == 1  # some input was skipped
    written = sorted(p.relative_to(output).as_posix() for p in output.rglob("*.npz"))
    assert written == ["sub/jump.npz", "walk.npz"]
    assert not [p for p in output.rglob("*") if p.name.startswith(".")]  # no temporary files left
    clip = MotionClip.load(output / "walk.npz")
    assert clip.fps == 50.0 and clip.name == "walk" and clip.text == "walk forward"
    report = json.loads((output / "retarget_report.json").read_text())
    assert report["written"] == 2 and list(report["skipped"]) == ["broken.npz"]
    assert "not a readable .npz" in report["skipped"]["broken.npz"]
    assert report["quality"]["clips"] == 2 and report["quality"]["ee_error_mean"] < 0.05
    markdown = (output / "retarget_report.md").read_text()
    assert "broken.npz" in markdown and "end-effector error" in markdown
    printed = capsys.readouterr().out
    assert "skipped 1 inputs" in printed and "broken.npz" in printed
    # Re-running with --skip-existing keeps the clips and retargets nothing.
    assert cli_main([str(source), str(output), "--no-progress", "--skip-existing"]) == 1
    assert json.loads((output / "retarget_report.json").read_text())["already_existing"] == ["sub/jump.npz",
                                                                                            "walk.npz"]


def test_cli_reads_a_humanml3d_folder(tmp_path):
    formats = pytest.importorskip("generation.smpl.formats")
    root, output = tmp_path / "HumanML3D", tmp_path / "out"
    (root / "new_joints").mkdir(parents=True)
    (root / "texts").mkdir()
    positions, _ = forward_kinematics(walk(duration=2.0, fps=20.0).to_z_up())
    np.save(root / "new_joints" / "000001.npy", formats.world_to_humanml3d(positions).astype(np.float32))
    (root / "texts" / "000001.txt").write_text("a person walks forward#a/DET person/NOUN walk/VERB#0.0#0.0\n")
    np.save(root / "new_joints" / "000002.npy", np.zeros((8, 21, 3)))  # wrong joint count
    (root / "texts" / "000002.txt").write_text("nothing#nothing/NOUN#0.0#0.0\n")
    assert cli_main([str(root), str(output), "--no-progress", "--format", "humanml3d"]) == 1
    clip = MotionClip.load(output / "000001.npz")
    assert clip.text == "a person walks forward" and clip.fps == 50.0
    assert clip.root_pos[-1, 0] - clip.root_pos[0, 0] > 1.0  # walked forward along +x
    report = json.loads((output / "retarget_report.json").read_text())
    assert list(report["skipped"]) == ["new_joints/000002.npy"] and "(T, 22, 3)" in report["skipped"]["new_joints/000002.npy"]
    assert report["quality"]["by_input"]["joints"]["clips"] == 1


def _joint_csv(path, positions, names, fps, **sidecar):
    """A joint-position CSV (time column, ``<joint>_x,_y,_z``) with a sidecar JSON when ``sidecar``."""
    header = ",".join(["time", *(f"{n}_{a}" for n in names for a in "xyz")])
    table = np.concatenate((np.arange(len(positions))[:, None] / fps, positions.reshape(len(positions), -1)), axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.12g")
    if sidecar:
        path.with_suffix(".json").write_text(json.dumps(sidecar))


def test_cli_retargets_joint_position_files(tmp_path):
    from generation.smpl import joint_positions as jp
    from generation.smpl.name_maps import load_name_map

    source, output = tmp_path / "in", tmp_path / "out"
    positions, _ = forward_kinematics(walk(duration=1.0).to_z_up())  # (31, 22, 3) Z-up metres at 30 fps
    xsens = [next(iter(load_name_map("xsens_mvn")[name])) for name in skeleton.JOINT_NAMES]
    _joint_csv(source / "walk.csv", 100.0 * positions @ Y_UP_TO_Z_UP, xsens, 30.0, up_axis="y", units="cm",
               text="walk forward")
    (source / "sub").mkdir()
    np.save(source / "sub" / "walk.npy", positions)
    (source / "sub" / "walk.json").write_text(json.dumps({"joint_names": list(skeleton.JOINT_NAMES),
                                                          "up_axis": "z", "units": "m"}))  # fps: --input-fps
    mixamo = [next(iter(load_name_map("mixamo")[name])) for name in skeleton.JOINT_NAMES]
    jp.save_joint_positions(source / "mixamo.npz", 1000.0 * positions, mixamo, 30.0, units="mm")
    (source / "notes.txt").write_text("not a motion")
    assert cli_main([str(source), str(output), "--no-progress", "--input-fps", "30"]) == 0
    written = sorted(p.relative_to(output).as_posix() for p in output.rglob("*.npz"))
    assert written == ["mixamo.npz", "sub/walk.npz", "walk.npz"]
    clips = [MotionClip.load(output / name) for name in written]
    assert clips[2].text == "walk forward" and clips[2].fps == 50.0
    assert clips[2].root_pos[-1, 0] - clips[2].root_pos[0, 0] > 0.4  # Y-up +z forward became +x
    for clip in clips[:2]:  # the same motion in three containers, units, up axes and namings: the same clip
        np.testing.assert_allclose(clip.root_pos, clips[2].root_pos, atol=1e-5)
        np.testing.assert_allclose(clip.joint_pos, clips[2].joint_pos, atol=1e-4)
    report = json.loads((output / "retarget_report.json").read_text())
    assert report["quality"]["by_input"]["joints"]["clips"] == 3 and report["skipped"] == {}


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_cli_refuses_folders_without_inputs_and_bad_arguments(tmp_path, capsys):
    empty, out = tmp_path / "empty", tmp_path / "out"
    empty.mkdir()
    assert cli_main([str(empty), str(out), "--no-progress"]) == 2
    assert "no auto motion inputs" in _one_error_line(capsys) and not out.exists()
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("hello")
    np.save(junk / "lonely.npy", np.zeros((4, 22, 3)))  # no sidecar .json: not an input under auto
    assert cli_main([str(junk), str(out), "--no-progress"]) == 2
    line = _one_error_line(capsys)
    assert "found 1 .npy, 1 .txt" in line and "sidecar <stem>.json" in line
    assert cli_main([str(junk), str(junk / "."), "--no-progress"]) == 2
    assert "is the input folder" in _one_error_line(capsys)
    (tmp_path / "map.json").write_text('{"pelvis": "Hips"}')
    for args in (["--units", "inch"], ["--input-fps", "0"], ["--format", "bvh"], ["--name-map", "missing.json"],
                 ["--name-map", str(tmp_path / "map.json")], ["--fps", "-5"]):
        assert cli_main([str(junk), str(out), "--no-progress", *args]) == 2, args
        _one_error_line(capsys)
    assert cli_main([]) == 2
    assert "required" in _one_error_line(capsys)


def test_cli_skips_an_input_whose_output_is_taken_and_a_broken_file(tmp_path, capsys):
    from generation.smpl import joint_positions as jp

    source, out = tmp_path / "in", tmp_path / "out"
    positions, _ = forward_kinematics(walk(duration=1.0).to_z_up())
    _joint_csv(source / "walk.csv", positions, skeleton.JOINT_NAMES, 30.0)
    jp.save_joint_positions(source / "walk.npz", positions, skeleton.JOINT_NAMES, 30.0)
    (tmp_path / "map.json").write_text(json.dumps({name: name for name in skeleton.JOINT_NAMES}))
    assert cli_main([str(source), str(out), "--no-progress", "--format", "joints", "--up-axis", "z",
                     "--units", "m", "--name-map", str(tmp_path / "map.json")]) == 1
    report = json.loads((out / "retarget_report.json").read_text())
    assert report["written"] == 1 and "would be the output of walk.csv" in report["skipped"]["walk.npz"]
    assert cli_main([str(source), str(out), "--no-progress", "--skip-existing", "--up-axis", "z", "--units", "m"]) == 1
    report = json.loads((out / "retarget_report.json").read_text())  # auto finds both; the clash still skips
    assert report["already_existing"] == ["walk.csv"] and list(report["skipped"]) == ["walk.npz"]
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "bad.npz").write_bytes(b"PK\x03\x04 not a zip")
    capsys.readouterr()
    assert cli_main([str(broken), str(tmp_path / "out2"), "--no-progress"]) == 2  # nothing could be retargeted
    assert "skipped 1 inputs" in capsys.readouterr().out


def test_ground_shift_puts_stance_feet_on_the_floor_and_none_below():
    from generation.retarget.ik import ground_shift

    low = np.array([[0.02, 0.10], [0.02, 0.10], [0.08, 0.10], [0.09, -0.03], [0.00, 0.00]])
    contacts = np.array([[1, 0], [1, 0], [0, 0], [0, 1], [1, 1]], dtype=bool)
    shift = ground_shift(low, contacts, smoothing=0.0)
    np.testing.assert_allclose(shift, [-0.02, -0.02, 0.005, 0.03, 0.0])
    assert np.all((low + shift[:, None]).min(axis=1) >= -1e-12)
    assert np.all(ground_shift(np.full((4, 2), -0.01), np.zeros((4, 2), dtype=bool), 2.0) >= 0.01 - 1e-12)


@pytest.mark.slow
def test_speed_is_at_least_200_frames_per_second(retargeter):
    motion = walk(duration=10.0)
    retargeter.retarget(motion)  # warm up
    report = retargeter.retarget(motion).report
    assert report["frames_per_second"] >= 200.0
