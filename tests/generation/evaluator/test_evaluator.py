"""The shipped evaluator's sanity checks on motions it never saw, and evaluator training and persistence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from generation.data.dataset import BuildConfig, build
from generation.data.reader import read_motions
from generation.evaluator.metrics import evaluate, fid
from generation.evaluator.model import EvaluatorConfig, MotionTextEvaluator
from generation.evaluator.scoring import score_real
from generation.evaluator.text_encoder import SentenceEncoder
from generation.evaluator.training import EvaluatorTrainConfig, EvaluatorTrainer
from generation.smpl.motion import SMPLMotion
from generation.training_state import StateError

SHIPPED = Path(__file__).resolve().parents[3] / "checkpoints" / "evaluator_cpu"


@pytest.fixture(scope="module")
def heldout(tmp_path_factory) -> list[SMPLMotion]:
    """96 motions of a seed the shipped evaluator was not trained on (its dataset used seed 0)."""
    out = tmp_path_factory.mktemp("scoring") / "ds"
    build(out, BuildConfig(seed=12, ego_interaction=32, ego_general=0, text_only=64, zero_shot=0,
                           image_size=(32, 40), shard_size=32), workers=1)
    return read_motions(out, "train") + read_motions(out, "test")


@pytest.fixture(scope="module")
def shipped() -> MotionTextEvaluator:
    return MotionTextEvaluator.from_pretrained(SHIPPED)


@pytest.fixture(scope="module")
def sentences() -> SentenceEncoder:
    return SentenceEncoder()


def test_minilm_loads_offline_and_embeds_meaning(sentences):
    emb = sentences.encode(["walk to the sofa and sit down", "go and sit on the couch", "kick the red ball"])
    assert emb.shape == (3, 384)
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)
    assert emb[0] @ emb[1] > emb[0] @ emb[2] + 0.2  # paraphrases nearer than another task


def test_real_pairs_score_far_better_than_shuffled_pairs(shipped, heldout):
    emb = shipped.embed_motions(heldout)
    texts = [m.texts or [m.text] for m in heldout]
    real = evaluate(shipped.embed_texts, emb, texts, repetitions=5)
    shuffled = evaluate(shipped.embed_texts, emb[np.random.default_rng(0).permutation(len(emb))], texts,
                        repetitions=5)
    assert real["r3"].mean > 0.6 and real["r3"].mean > shuffled["r3"].mean + 0.4, (real, shuffled)
    assert real["mm_dist"].mean < shuffled["mm_dist"].mean


def test_fid_between_halves_is_small_and_grows_with_noise(shipped, heldout):
    report = score_real(shipped, heldout, repetitions=5)
    emb = shipped.embed_motions(heldout)
    rng = np.random.default_rng(0)
    scores = []
    for sigma in (0.05, 0.15, 0.4):
        noisy = [SMPLMotion(fps=m.fps, pose=m.pose + sigma * rng.standard_normal(m.pose.shape), trans=m.trans)
                 for m in heldout]
        scores.append(fid(emb, shipped.embed_motions(noisy)))
    assert scores[0] < scores[1] < scores[2], scores
    assert report["fid_halves"].mean < scores[1], (report["fid_halves"], scores)


def test_save_load_gives_identical_embeddings(tmp_path, shipped, heldout):
    shipped.save_pretrained(tmp_path / "copy")
    again = MotionTextEvaluator.from_pretrained(tmp_path / "copy")
    np.testing.assert_array_equal(again.embed_motions(heldout[:4]), shipped.embed_motions(heldout[:4]))
    (tmp_path / "copy" / "model.safetensors").write_bytes(b"broken")
    with pytest.raises(ValueError, match="unreadable safetensors"):
        MotionTextEvaluator.from_pretrained(tmp_path / "copy")


def test_training_resumes_exactly_and_learns(tmp_path, heldout, sentences):
    config = EvaluatorTrainConfig(out_dir=str(tmp_path / "a"), dataset="unused", epochs=6, batch_size=16,
                                  width=32, embed_dim=32, eval_clips=32, checkpoint_every=1000)
    straight = EvaluatorTrainer(config, heldout[:64], heldout[64:], sentences=sentences)
    straight.train(progress=False)
    steps = straight.total_steps
    resumed_config = EvaluatorTrainConfig(**{**config.to_dict(), "out_dir": str(tmp_path / "b")})
    EvaluatorTrainer(resumed_config, heldout[:64], heldout[64:], sentences=sentences).train(
        progress=False, stop_after=steps // 2 + 1)
    resumed = EvaluatorTrainer(resumed_config, heldout[:64], heldout[64:], sentences=sentences, resume=True)
    resumed.train(progress=False)
    a = [h["loss"] for h in straight.history["train"]]
    assert a == [h["loss"] for h in resumed.history["train"]]
    for key, value in straight.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key]), key
    k = max(2, steps // 4)
    assert np.mean(a[-k:]) < np.mean(a[:k])


def test_the_texts_an_evaluator_scores_against_are_stored_and_checked(tmp_path, heldout, sentences):
    config = EvaluatorTrainConfig(out_dir=str(tmp_path / "run"), dataset="unused", epochs=2, batch_size=16,
                                  width=32, embed_dim=32, eval_clips=32, checkpoint_every=1000, texts="placement")
    trainer = EvaluatorTrainer(config, heldout[:64], heldout[64:], sentences=sentences)
    trainer.train(progress=False, stop_after=2)
    again = MotionTextEvaluator.from_pretrained(tmp_path / "run" / "evaluator")
    assert again.config.texts == "placement"
    assert MotionTextEvaluator.from_pretrained(SHIPPED).config.texts == "instruction"  # saved before the field
    with pytest.raises(StateError, match="trained on placement texts"):
        EvaluatorTrainer(EvaluatorTrainConfig(**{**config.to_dict(), "texts": "instruction"}), heldout[:64],
                         heldout[64:], sentences=sentences, resume=True)
    with pytest.raises(ValueError, match="texts must be one of"):
        EvaluatorTrainConfig(texts="layout")
    with pytest.raises(ValueError, match="texts must be one of"):
        EvaluatorConfig(texts="layout")
