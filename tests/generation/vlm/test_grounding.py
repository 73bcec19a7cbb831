"""Stage 0, grounding pretraining of the tiny vision tower: labels by hand, what trains, exact resume, the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from generation.vlm import cli
from generation.vlm.grounding import (
    FINAL_DIR,
    INITIAL_DIR,
    PROP_KINDS,
    GroundingConfig,
    GroundingTrainer,
    grounding_loss,
    token_labels,
)
from generation.vlm.model import MotionGenerator


def config(small_dataset, vqvae_dir, out_dir, **changes) -> GroundingConfig:
    values = {"dataset": str(small_dataset), "out_dir": str(out_dir), "motion_tokenizer": str(vqvae_dir),
              "text_vocab_size": 300, "epochs": 3, "batch_size": 4, "warmup_steps": 2, "eval_samples": 4,
              **changes}
    return GroundingConfig(**values)


def test_token_labels_by_hand():
    # A 4 x 6 image as 2 x 3 tokens of 2 x 2 pixels; a ball (prop 0) and a box (prop 1).
    seg = np.full((4, 6), -1)
    seg[0:2, 0:2] = 0  # token (0, 0): all ball
    seg[0, 2] = 0  # token (0, 1): a quarter ball ...
    seg[1, 3] = 1  # ... and a quarter box
    seg[2:4, 4:6] = 1  # token (1, 2): all box
    xy = np.array([[1.0, 2.0], [3.0, -1.0]])
    cov, pos = token_labels(seg, ["ball", "box"], xy, (2, 3))
    ball, box = PROP_KINDS.index("ball"), PROP_KINDS.index("box")
    assert cov.shape == (6, len(PROP_KINDS)) and pos.shape == (6, 2)
    np.testing.assert_allclose(cov[:, ball], [1, 0.25, 0, 0, 0, 0])
    np.testing.assert_allclose(cov[:, box], [0, 0.25, 0, 0, 0, 1])
    assert cov.sum() == pytest.approx(2.5)
    np.testing.assert_allclose(pos[0], [1, 2])
    np.testing.assert_allclose(pos[1], [2.0, 0.5])  # the two props' positions, weighted equally
    np.testing.assert_allclose(pos[5], [3, -1])
    np.testing.assert_allclose(pos[[2, 3, 4]], 0)  # nothing shown
    with pytest.raises(ValueError, match="split"):
        token_labels(np.zeros((5, 6)), [], np.zeros((0, 2)), (2, 3))


def test_loss_by_hand():
    logits = torch.zeros(1, 2, len(PROP_KINDS))
    coverage = torch.zeros(1, 2, len(PROP_KINDS))
    coverage[0, 0, 0] = 0.5  # token 0 half covered; token 1 empty
    position, target = torch.zeros(1, 2, 2), torch.tensor([[[0.5, 2.0], [9.0, 9.0]]])
    terms = grounding_loss(logits, position, coverage, target, coverage_weight=10.0, position_weight=1.0)
    assert float(terms["coverage"]) == pytest.approx(np.log(2.0))  # BCE at logit 0 is log 2 whatever the target
    # Token 0 only (weight 0.5, normalised away): smooth L1 of 0.5 (0.125) plus of 2.0 (1.5).
    assert float(terms["position"]) == pytest.approx(0.125 + 1.5)
    assert float(terms["total"]) == pytest.approx(10 * np.log(2.0) + 1.625)


def test_trains_only_the_tower_and_resumes_exactly(small_dataset, vqvae_dir, tmp_path):
    from generation.data.reader import read_split

    straight = GroundingTrainer(config(small_dataset, vqvae_dir, tmp_path / "a"))
    images = len(read_split(small_dataset, "train", columns=["id"], sources=["ego_interaction", "ego_general"]))
    assert len(straight.rows) == images and straight.steps_per_epoch == images // 4  # every training image
    assert straight.rows.coverage.sum() > 0  # the props are seen
    straight.train(progress=False)
    first = GroundingTrainer(config(small_dataset, vqvae_dir, tmp_path / "b"))
    first.train(progress=False, stop_after=4)
    resumed = GroundingTrainer(config(small_dataset, vqvae_dir, tmp_path / "b"), resume=True)
    assert resumed.step == 4
    resumed.train(progress=False)
    assert [h["loss"] for h in straight.history.train] == [h["loss"] for h in resumed.history.train]
    for name, value in straight.parameters.items():
        assert torch.equal(value, resumed.parameters[name]), name
    assert len(straight.history.eval) == 3 and "target_error_m" in straight.history.eval[-1]

    # final/ is a generator folder: the tower changed, the language model is the one it was built with.
    initial = MotionGenerator.from_pretrained(tmp_path / "a" / INITIAL_DIR)
    final = MotionGenerator.from_pretrained(tmp_path / "a" / FINAL_DIR)
    changed = {n for n, p in final.model.named_parameters()
               if not torch.equal(p, dict(initial.model.named_parameters())[n])}
    assert changed and all(n.startswith("model.visual.") for n in changed)
    assert any(".merger." in n for n in changed) and any(".blocks." in n for n in changed)


def test_the_loss_falls_when_fitting_a_few_images(small_dataset, vqvae_dir, tmp_path):
    trainer = GroundingTrainer(config(small_dataset, vqvae_dir, tmp_path / "fit", epochs=40, lr=3e-3,
                                      max_train_samples=4, batch_size=4, eval_samples=0))
    trainer.train(progress=False)
    losses = [h["loss"] for h in trainer.history.train]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_cli_refuses_sources_without_images_and_a_missing_tokenizer(small_dataset, vqvae_dir, tmp_path, capsys):
    with pytest.raises(ValueError, match="images"):
        GroundingConfig(dataset="x", sources=("text_only",))
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["ground", "--dataset", str(small_dataset), "--out-dir", str(tmp_path / "r"),
                  "--motion-tokenizer", str(tmp_path / "none")])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and "no such folder" in err
    assert not (tmp_path / "r").exists()
    assert cli.main(["-q", "ground", "--dataset", str(small_dataset), "--out-dir", str(tmp_path / "ok"),
                     "--motion-tokenizer", str(vqvae_dir), "--text-vocab-size", "300", "--epochs", "1",
                     "--batch-size", "8", "--eval-samples", "2"]) == 0
    assert (tmp_path / "ok" / FINAL_DIR / "config.json").is_file()
