"""The shipped CPU-budget tokenizer on motions of a seed it never saw: reconstruction and round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from generation.data.reader import read_motions
from generation.tokenizer.metrics import reconstruction_metrics
from generation.tokenizer.model import MotionVQVAE

SHIPPED = Path(__file__).resolve().parents[3] / "checkpoints" / "tokenizer_cpu"


@pytest.fixture(scope="module")
def tokenizer() -> MotionVQVAE:
    return MotionVQVAE.from_pretrained(str(SHIPPED))


def test_shipped_tokenizer_reconstructs_unseen_motions(tokenizer, small_dataset):
    motions = read_motions(small_dataset, "train") + read_motions(small_dataset, "test")
    metrics = reconstruction_metrics(tokenizer, motions)
    assert metrics["mpjpe_mm"] < 40.0, metrics
    assert metrics["foot_slide_mm"] < metrics["foot_slide_ref_mm"] + 5.0, metrics


def test_round_trip_keeps_length_start_and_rate(tokenizer, small_dataset):
    motion = read_motions(small_dataset, "test")[0]
    ids = tokenizer.encode(motion)
    assert ids.shape == (int(np.ceil(motion.num_frames / 4)),) and ids.max() < 2048
    out = tokenizer.round_trip(motion)
    assert out.num_frames == motion.num_frames and out.fps == 30.0
    np.testing.assert_allclose(out.trans[0, :2], motion.trans[0, :2])
    decoded = tokenizer.decode(ids)  # the default start: the pelvis at the origin, as in the dataset
    np.testing.assert_allclose(decoded.trans[0, :2], motion.trans[0, :2], atol=1e-6)
