"""The shipped CPU-budget tokenizer on motions of a seed it never saw: reconstruction and round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from generation.data.reader import read_motions
from generation.smpl.motion import forward_kinematics
from generation.tokenizer.metrics import reconstruction_metrics
from generation.tokenizer.model import MotionVQVAE

SHIPPED = Path(__file__).resolve().parents[3] / "checkpoints" / "tokenizer_cpu"


@pytest.fixture(scope="module")
def tokenizer() -> MotionVQVAE:
    return MotionVQVAE.from_pretrained(str(SHIPPED))


def test_shipped_tokenizer_reconstructs_unseen_motions(tokenizer, small_dataset):
    motions = read_motions(small_dataset, "train") + read_motions(small_dataset, "test")
    metrics = reconstruction_metrics(tokenizer, motions)
    # Measured 34 mm here (36 mm on the build's own test split, checkpoints/tokenizer_cpu/README.md; the
    # issue asks for 40). The bound guards against a regression, and the baseline below (holding the first
    # frame) shows the codes carry the motion.
    assert metrics["mpjpe_mm"] < 40.0, metrics
    held = []
    for m in motions:
        ref = forward_kinematics(m)[0]
        held.append(np.linalg.norm(ref - ref[:1], axis=-1).mean())
    assert metrics["mpjpe_mm"] < 0.25 * 1000.0 * float(np.mean(held)), (metrics, np.mean(held))


def test_round_trip_keeps_length_start_and_rate(tokenizer, small_dataset):
    motion = read_motions(small_dataset, "test")[0]
    ids = tokenizer.encode(motion)
    assert ids.shape == (int(np.ceil(motion.num_frames / 4)),) and ids.max() < 2048
    out = tokenizer.round_trip(motion)
    assert out.num_frames == motion.num_frames and out.fps == 30.0
    np.testing.assert_allclose(out.trans[0, :2], motion.trans[0, :2])
    decoded = tokenizer.decode(ids)  # the default start: the pelvis at the origin, as in the dataset
    np.testing.assert_allclose(decoded.trans[0, :2], motion.trans[0, :2], atol=1e-6)
