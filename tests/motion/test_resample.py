from __future__ import annotations

import numpy as np
import pytest

from zerowbc_envs.motion.clip import MotionClip, unpack_g_inter
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.motion.resample import resample, resample_times
from zerowbc_envs.robots import g1_data
from zerowbc_envs.utils.rotations import quat_angle_error, yaw_of, yaw_quat


def smooth_clip(fps: float = 30.0, frames: int = 91, yaw_rate: float = 0.7) -> MotionClip:
    """Slow sinusoidal joints, a root walking forward while turning at a constant rate."""
    t = np.arange(frames) / fps
    phase = np.linspace(0.0, 3.0, 29)
    joint_pos = g1_data.default_joint_pos() + 0.2 * np.sin(2 * np.pi * 0.4 * t[:, None] + phase)
    root_pos = np.stack((0.3 * t, 0.02 * np.sin(2 * np.pi * 0.5 * t), 0.76 + 0.01 * np.cos(2 * np.pi * 0.5 * t)), -1)
    return clip_from_joint_angles(fps, joint_pos, root_pos, yaw_quat(yaw_rate * t), name="smooth",
                                  text="turn", source="test", difficulty=3)


def test_same_rate_is_a_no_op() -> None:
    clip = smooth_clip(fps=50.0)
    assert resample(clip, 50.0) is clip


def test_grid_keeps_the_duration() -> None:
    times = resample_times(91, 30.0, 50.0)
    assert len(times) == 151 and times[-1] == pytest.approx(3.0)
    # 1/3 s is not on the 50 fps grid: the nearest grid point (0.34 s) is clamped to the end.
    times = resample_times(11, 30.0, 50.0)
    assert len(times) == 18 and times[-1] == pytest.approx(1 / 3)
    clip = resample(smooth_clip(frames=11), 50.0)
    assert abs(clip.duration - 1 / 3) <= 0.5 / 50


def test_round_trip_30_50_30() -> None:
    clip = smooth_clip()
    up = resample(clip, 50.0)
    assert up.num_frames == 151 and up.fps == 50.0
    back = resample(up, 30.0)
    assert back.num_frames == clip.num_frames
    # Two linear interpolations of slow motions: errors of order h^2 f'' / 8.
    for key, tol in (("joint_pos", 1e-3), ("root_pos", 1e-4), ("body_pos_w", 1e-3),
                     ("joint_vel", 1e-2), ("body_lin_vel_w", 1e-2)):
        np.testing.assert_allclose(getattr(back, key), getattr(clip, key), atol=tol, err_msg=key)
    # g_inter: positions, then velocities.
    for got, want, tol in zip(unpack_g_inter(back.g_inter), unpack_g_inter(clip.g_inter), (1e-3, 1e-2, 1e-2),
                              strict=True):
        np.testing.assert_allclose(got, want, atol=tol)
    assert np.max(quat_angle_error(back.body_quat_w, clip.body_quat_w)) < 3e-3  # chains of joints
    assert (back.name, back.text, back.source, back.difficulty) == ("smooth", "turn", "test", 3)


def test_shared_frames_are_exact() -> None:
    clip = smooth_clip()
    up = resample(clip, 50.0)
    # t = k / 10 s is a frame of both grids: every 3rd source frame, every 5th new one.
    for key in ("joint_pos", "joint_vel", "root_pos", "root_lin_vel", "body_pos_w", "body_ang_vel_w", "g_inter"):
        np.testing.assert_allclose(getattr(up, key)[::5], getattr(clip, key)[::3], atol=1e-12, err_msg=key)


def test_slerp_of_constant_yaw_rate_is_exact() -> None:
    rate = 0.7
    up = resample(smooth_clip(yaw_rate=rate), 50.0)
    t = np.arange(up.num_frames) / 50.0
    np.testing.assert_allclose(yaw_of(up.root_quat), rate * t, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(up.body_quat_w, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(yaw_of(up.body_quat_w[:, 0]), rate * t, atol=1e-12)  # the pelvis


def test_velocities_are_interpolated_not_recomputed() -> None:
    clip = smooth_clip()
    up = resample(clip, 50.0)
    # Midway between source frames 0 and 1 (t = 1/60 s is not on the 50 fps grid; frame 1 is t = 0.02).
    w = 0.02 * 30.0
    expected = (1 - w) * clip.root_lin_vel[0] + w * clip.root_lin_vel[1]
    np.testing.assert_allclose(up.root_lin_vel[1], expected, atol=1e-12)


def test_bad_rate() -> None:
    with pytest.raises(ValueError, match="fps"):
        resample(smooth_clip(frames=5), 0.0)
