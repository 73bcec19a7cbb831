"""Tokenizer features: time-continuous axis-angle that still describes the same rotations."""

from __future__ import annotations

import numpy as np
import pytest

from generation.tokenizer.features import continuous_axis_angle
from zerowbc_envs.utils import rotations as rot


def canonical(aa: np.ndarray) -> np.ndarray:
    """Axis-angle with angle <= pi, as a file would store it."""
    return rot.quat_to_axis_angle(rot.axis_angle_to_quat(aa))


def same_rotation(a: np.ndarray, b: np.ndarray) -> bool:
    qa, qb = rot.axis_angle_to_quat(a), rot.axis_angle_to_quat(b)
    return bool(np.all(np.abs(np.abs(np.sum(qa * qb, axis=-1)) - 1.0) < 1e-9))


@pytest.mark.parametrize("turns", [0.75, 1.75, 2.0, 3.65])
def test_a_long_turn_becomes_continuous_and_keeps_its_rotations(turns):
    yaw = np.linspace(0.0, turns * 2 * np.pi, 121)
    truth = np.stack([0.2 * np.sin(yaw), np.zeros_like(yaw), yaw], axis=1)
    stored = canonical(truth)
    assert np.linalg.norm(np.diff(stored, axis=0), axis=1).max() > 5.0  # the file's wrap at pi
    out = continuous_axis_angle(stored[:, None])[:, 0]
    step = np.linalg.norm(np.diff(truth, axis=0), axis=1).max()
    assert np.linalg.norm(np.diff(out, axis=0), axis=1).max() < 1.5 * step
    assert same_rotation(out, stored)


def test_small_rotations_are_left_alone():
    rng = np.random.default_rng(0)
    aa = 0.3 * rng.standard_normal((50, 22, 3)) / 10 + 0.5
    np.testing.assert_array_equal(continuous_axis_angle(aa), aa)


def test_translation_features_are_steps_and_height_and_integrate_back():
    from generation.smpl.motion import SMPLMotion
    from generation.tokenizer.features import PELVIS_AT_ORIGIN, features_to_motion, motion_to_features

    rng = np.random.default_rng(3)
    trans = np.cumsum(rng.normal(0.0, 0.02, (40, 3)), axis=0) + np.array([2.0, -1.0, 0.9])
    motion = SMPLMotion(fps=30.0, pose=0.1 * rng.standard_normal((40, 66)), trans=trans)
    features = motion_to_features(motion)
    np.testing.assert_allclose(features[1:, 66:68], np.diff(trans[:, :2], axis=0), atol=1e-6)
    np.testing.assert_allclose(features[0, 66:68], features[1, 66:68])
    np.testing.assert_allclose(features[:, 68], trans[:, 2], atol=1e-6)
    back = features_to_motion(features, start_xy=trans[0, :2])
    np.testing.assert_allclose(back.trans, trans, atol=1e-5)
    np.testing.assert_allclose(features_to_motion(features).trans[0, :2], PELVIS_AT_ORIGIN)
