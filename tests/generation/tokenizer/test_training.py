"""Tokenizer training: exact resume, checkpoints that are data only, the CLI's errors, the metrics' values."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from generation.data.reader import read_motions
from generation.smpl.motion import SMPLMotion, forward_kinematics
from generation.tokenizer import cli
from generation.tokenizer.metrics import foot_slide, reconstruction_metrics
from generation.tokenizer.pretrained import load_pretrained
from generation.tokenizer.training import (
    CHECKPOINT_NAME,
    PRETRAINED_DIR,
    MotionWindows,
    TokenizerTrainConfig,
    TokenizerTrainer,
)
from generation.training_state import StateError, load_state


@pytest.fixture(scope="module")
def motions(small_dataset):
    return read_motions(small_dataset, "train"), read_motions(small_dataset, "test")


def tiny_config(out_dir, **changes) -> TokenizerTrainConfig:
    return TokenizerTrainConfig.preset("tiny", out_dir=str(out_dir), dataset="unused", eval_clips=2,
                                       checkpoint_every=1000, **changes)


def test_reader_gives_start_frame_motions_with_texts(motions):
    train, test = motions
    assert len(train) + len(test) == 8 + 8 + 16  # the zero-shot split is separate
    for motion in train[:5]:
        assert motion.fps == 30.0 and motion.text and motion.texts
        pelvis = forward_kinematics(motion)[0][0, 0]
        np.testing.assert_allclose(pelvis[:2], 0.0, atol=1e-3)  # the pelvis starts at the start frame's origin


def test_resume_continues_the_loss_curve_exactly(tmp_path, motions):
    train, test = motions
    straight = TokenizerTrainer(tiny_config(tmp_path / "a"), train, test)
    straight.train(progress=False)
    steps = straight.total_steps
    assert steps >= 6

    first = TokenizerTrainer(tiny_config(tmp_path / "b"), train, test)
    first.train(progress=False, stop_after=steps // 2 + 1)  # mid-epoch
    resumed = TokenizerTrainer(tiny_config(tmp_path / "b"), train, test, resume=True)
    assert resumed.step == steps // 2 + 1
    resumed.train(progress=False)

    a = [h["total"] for h in straight.history.train]
    b = [h["total"] for h in resumed.history.train]
    assert len(a) == len(b) == steps
    assert a == b
    for key, value in straight.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key]), key
    history = json.loads((tmp_path / "b" / "history.json").read_text())
    assert [h["step"] for h in history["train"]] == list(range(1, steps + 1))


def test_checkpoint_is_safetensors_and_pretrained_folder_matches(tmp_path, motions):
    train, test = motions
    trainer = TokenizerTrainer(tiny_config(tmp_path), train, test)
    trainer.train(progress=False, stop_after=3)
    tensors, meta = load_state(tmp_path / CHECKPOINT_NAME, "zerowbc.tokenizer-train")
    assert meta["step"] == 3 and meta["config"]["model"] == "tiny"
    model = load_pretrained(tmp_path / PRETRAINED_DIR)
    for key, value in model.state_dict().items():
        assert torch.equal(value, tensors[f"model/{key}"])
    with pytest.raises(StateError, match="expected 'zerowbc.other'"):
        load_state(tmp_path / CHECKPOINT_NAME, "zerowbc.other")
    (tmp_path / "broken.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(StateError, match="not a readable checkpoint"):
        load_state(tmp_path / "broken.safetensors", "zerowbc.tokenizer-train")


def test_training_lowers_the_loss(tmp_path, motions):
    train, test = motions
    trainer = TokenizerTrainer(tiny_config(tmp_path, epochs=4), train, test)
    trainer.train(progress=False)
    totals = [h["total"] for h in trainer.history.train]
    k = max(3, len(totals) // 5)
    assert np.mean(totals[-k:]) < 0.8 * np.mean(totals[:k])
    assert trainer.history.eval and trainer.history.eval[-1]["mpjpe_mm"] > 0


def test_windows_cover_each_frame_once_per_epoch_on_average():
    lengths = [40, 80, 120]
    motions = [SMPLMotion(fps=30.0, pose=np.full((n, 66), 0.1 * i), trans=np.zeros((n, 3))) for i, n in
               enumerate(lengths)]
    data = MotionWindows.from_motions(motions)
    assert data.windows_per_epoch(16) == 240 // 16
    clips, offsets = data.epoch_windows(16, np.random.default_rng(0))
    assert np.all(offsets + 16 <= data.lengths[clips])
    batch = data.batch(clips, offsets, 16)
    # Every window comes from one clip only: its pose channels are that clip's constant.
    np.testing.assert_allclose(batch[:, :, 3], np.repeat((0.1 * clips)[:, None], 16, axis=1), atol=1e-6)
    short = MotionWindows.from_motions([SMPLMotion(fps=30.0, pose=np.zeros((5, 66)), trans=np.arange(15.0)
                                                   .reshape(5, 3))])
    padded = short.batch(np.array([0]), np.array([0]), 8)
    # The last pose is held: height repeated, horizontal steps zero.
    np.testing.assert_allclose(padded[0, 5:, 66:], np.tile([0.0, 0.0, 14.0], (3, 1)))
    np.testing.assert_allclose(padded[0, :5, 66:68], 3.0)


def test_learning_rate_schedule_follows_the_milestones():
    config = TokenizerTrainConfig()
    assert config.learning_rate(0) == 2e-4 and config.learning_rate(149) == 2e-4
    assert config.learning_rate(150) == pytest.approx(1e-4) and config.learning_rate(400) == pytest.approx(2.5e-5)


@pytest.mark.parametrize("change, message", [
    ({"window": 30}, "multiple of 4"), ({"lr_milestones": (5, 3)}, "increasing"), ({"epochs": 0}, "positive"),
    ({"mixed_precision": "bf17"}, "mixed_precision"), ({"model": "huge"}, "unknown tokenizer preset"),
    ({"grad_clip": -1.0}, "grad_clip"),
])
def test_bad_configs_are_refused_where_built(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(TokenizerTrainConfig(), **change)


def test_cli_errors_are_one_line_with_status_2(tmp_path, capsys, small_dataset):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--dataset", str(tmp_path / "missing"), "--out-dir", str(tmp_path / "run")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a built dataset" in err
    assert not (tmp_path / "run").exists()  # nothing written for a refused start
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--resume", "--out-dir", str(tmp_path / "run")])
    assert exit_info.value.code == 2 and "no checkpoint" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["evaluate", "--tokenizer", str(tmp_path), "--dataset", str(small_dataset)])
    assert exit_info.value.code == 2 and "not a model folder" in capsys.readouterr().err


def test_cli_trains_resumes_and_evaluates(tmp_path, capsys, small_dataset):
    run = tmp_path / "run"
    args = ["-q", "train", "--dataset", str(small_dataset), "--out-dir", str(run), "--preset", "tiny",
            "--epochs", "1", "--eval-clips", "2"]
    assert cli.main(args) == 0
    with pytest.raises(SystemExit) as exit_info:  # a second start over the run is refused
        cli.main(args)
    assert exit_info.value.code == 2 and "already holds a run" in capsys.readouterr().err
    assert cli.main(["-q", "train", "--out-dir", str(run), "--resume", "--epochs", "2"]) == 0
    _, meta = load_state(run / CHECKPOINT_NAME, "zerowbc.tokenizer-train")
    assert meta["config"]["epochs"] == 2 and meta["config"]["window"] == 16  # kept from the run
    assert cli.main(["evaluate", "--tokenizer", str(run / PRETRAINED_DIR), "--dataset", str(small_dataset),
                     "--max-clips", "3"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["clips"] == 3 and report["mpjpe_mm"] > 0


class _ShiftedTokenizer:
    """Stands in for a tokenizer whose reconstruction is the input moved 10 cm along x."""

    class config:
        codebook_size = 8

    training = False

    def eval(self):
        return self

    def train(self, mode=True):
        return self

    def encode_with_length(self, motion):
        return np.array([0, 1, 1, 2]), motion.num_frames

    def round_trip(self, motion):
        return dataclasses.replace(motion, trans=motion.trans + np.array([0.1, 0.0, 0.0]))


def test_metrics_against_hand_computed_values():
    rng = np.random.default_rng(0)
    motion = SMPLMotion(fps=30.0, pose=0.1 * rng.standard_normal((20, 66)), trans=np.zeros((20, 3)))
    metrics = reconstruction_metrics(_ShiftedTokenizer(), [motion])
    assert metrics["mpjpe_mm"] == pytest.approx(100.0) and metrics["root_error_mm"] == pytest.approx(100.0)
    assert metrics["root_end_error_mm"] == pytest.approx(100.0)
    assert metrics["code_share"] == pytest.approx(3 / 8)
    p = np.array([1, 2, 1]) / 4
    assert metrics["perplexity"] == pytest.approx(np.exp(-(p * np.log(p)).sum()))
    assert metrics["foot_slide_mm"] == pytest.approx(metrics["foot_slide_ref_mm"])  # a constant shift never slides


def test_foot_slide_counts_only_planted_frames():
    positions = np.zeros((4, 22, 3))
    positions[:, :, 0] = np.arange(4)[:, None] * 0.01  # everything moves 1 cm per frame
    contacts = np.array([[True, False], [True, False], [True, True], [False, True]])
    total, count = foot_slide(positions, contacts)
    assert count == 2 + 1 and total == pytest.approx(0.03)
