"""The text-only MotionGPT-style baseline: same vocabulary and decoding, no image, trained by the same trainer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from PIL import Image

from generation.vlm.loading import load_generator
from generation.vlm.model import MotionGenerator
from generation.vlm.text_gpt import TextMotionGPT
from generation.vlm.training import FINAL_DIR, VLMTrainConfig, VLMTrainer


@pytest.fixture
def gpt(new_text_tokenizer, new_motion_tokenizer) -> TextMotionGPT:
    motion_tokenizer = new_motion_tokenizer(0)
    torch.manual_seed(0)
    return TextMotionGPT.from_config(new_text_tokenizer(), motion_tokenizer)


def test_labels_cover_only_the_answer_and_an_image_is_refused(gpt):
    sample = gpt.sample("kick the ball", codes=[3, 1, 4])
    prompt = gpt.tokenizer("kick the ball", add_special_tokens=False)["input_ids"]
    assert sample.input_ids.tolist() == prompt + [gpt.vocab.start_id, *gpt.vocab.codes_to_ids([3, 1, 4]),
                                                  gpt.vocab.end_id]
    labelled = sample.labels[sample.labels != -100].tolist()
    assert labelled == [*gpt.vocab.codes_to_ids([3, 1, 4]), gpt.vocab.end_id]
    with pytest.raises(ValueError, match="takes no image"):
        gpt.sample("kick the ball", np.zeros((28, 28, 3), np.uint8))
    with pytest.raises(ValueError, match="special tokens"):
        gpt.sample("kick <motion_end> the ball")


def test_left_padded_batch_decodes_as_each_prompt_alone(gpt):
    texts = ["kick the ball", "walk to the sofa and sit down", "wave"]
    together = gpt.generate_tokens_batch([None] * 3, texts, max_tokens=6)
    alone = [gpt.generate_tokens(None, t, max_tokens=6) for t in texts]
    for a, b in zip(together, alone):
        np.testing.assert_array_equal(a.codes, b.codes)
        assert ((a.codes >= 0) & (a.codes < gpt.vocab.codebook_size)).all() and 1 <= len(a) <= 6
    # The short-horizon mode continues the prefix with at most `horizon` new codes.
    more = gpt.generate_tokens(None, texts[0], prefix_codes=alone[0].codes[:2], horizon=3)
    assert len(more) <= 3


def test_save_and_load_round_trip_picks_the_right_class(gpt, tmp_path):
    gpt.save_pretrained(tmp_path / "gpt")
    loaded = load_generator(tmp_path / "gpt")
    assert isinstance(loaded, TextMotionGPT) and loaded.settings.modality == "text"
    for (n, a), (_, b) in zip(gpt.model.named_parameters(), loaded.model.named_parameters()):
        assert torch.equal(a, b), n
    np.testing.assert_array_equal(loaded.generate_tokens(None, "kick the ball", max_tokens=5).codes,
                                  gpt.generate_tokens(None, "kick the ball", max_tokens=5).codes)
    with pytest.raises(ValueError, match="not a zerowbc-motion-generator"):
        MotionGenerator.from_pretrained(tmp_path / "gpt")


def tiny(small_dataset, vqvae_dir, out_dir, **changes) -> VLMTrainConfig:
    return VLMTrainConfig.preset("tiny-test", dataset=str(small_dataset), out_dir=str(out_dir),
                                 motion_tokenizer=str(vqvae_dir), **changes)


def test_the_baseline_trains_and_resumes_through_the_vlm_trainer(small_dataset, vqvae_dir, tmp_path):
    config = tiny(small_dataset, vqvae_dir, tmp_path / "a", model="tiny-gpt", modality="text", epochs=2)
    straight = VLMTrainer(config)
    assert isinstance(straight.generator, TextMotionGPT)
    assert set(straight.parameters) == {n for n, _ in straight.generator.model.named_parameters()}
    straight.train(progress=False)
    half = VLMTrainer(tiny(small_dataset, vqvae_dir, tmp_path / "b", model="tiny-gpt", modality="text", epochs=2))
    half.train(progress=False, stop_after=2)
    resumed = VLMTrainer(tiny(small_dataset, vqvae_dir, tmp_path / "b", model="tiny-gpt", modality="text", epochs=2),
                         resume=True)
    resumed.train(progress=False)
    assert [h["loss"] for h in straight.history.train] == [h["loss"] for h in resumed.history.train]
    final = load_generator(tmp_path / "b" / FINAL_DIR)
    assert isinstance(final, TextMotionGPT)
    # The same BPE as the VLM's tiny model would get: the same tokens for the same text.
    vlm = VLMTrainer(tiny(small_dataset, vqvae_dir, tmp_path / "c", epochs=1))
    assert final.tokenizer.get_vocab() == vlm.generator.tokenizer.get_vocab()


@pytest.mark.parametrize("change, message", [
    ({"model": "tiny-gpt"}, "tiny-gpt"), ({"model": "tiny-gpt", "modality": "text", "train_mode": "lora"}, "tiny-gpt"),
    ({"modality": "audio"}, "modality must be one of"),
])
def test_bad_baseline_configs_are_refused(change, message):
    with pytest.raises(ValueError, match=message):
        VLMTrainConfig(**change)


@pytest.mark.parametrize("modality", ["text", "image"])
def test_a_modality_run_shows_only_its_input_and_records_it(small_dataset, vqvae_dir, tmp_path, modality):
    trainer = VLMTrainer(tiny(small_dataset, vqvae_dir, tmp_path, modality=modality, epochs=1))
    pick, texts = trainer.step_rows(0)
    batch = trainer._micro_batches(pick, texts)[0]
    tokenizer = trainer.generator.tokenizer
    images_in_data = sum(trainer.rows.table[int(i)]["image"] is not None for i in pick)
    assert images_in_data > 0  # the rows have images: withholding them is the run's doing
    if modality == "text":
        assert "pixel_values" not in batch and not batch["mm_token_type_ids"].any()
    else:
        assert batch["pixel_values"].shape[0] > 0
        words = [tokenizer.decode(row) for row in batch["input_ids"]]
        assert all("do what the scene in front of you calls for" in w for w in words)
    trainer.train(progress=False)
    final = load_generator(tmp_path / FINAL_DIR)
    assert final.settings.modality == modality
    # Stage 2 of a modality run keeps its modality: another one is refused.
    other = "image_text"
    with pytest.raises(ValueError, match="trained on modality"):
        VLMTrainer(VLMTrainConfig.preset("tiny-test", stage="stage2", model=str(tmp_path / FINAL_DIR),
                                         dataset=str(small_dataset), out_dir=str(tmp_path / "s2"), modality=other))


def test_a_model_reads_only_its_modality_and_the_text_baseline_serves(gpt, tmp_path):
    from generation.server.service import GenerationService
    from generation.server.settings import ServerSettings
    from generation.vlm.modality import NEUTRAL_INSTRUCTION

    image = np.full((28, 28, 3), 128, np.uint8)
    assert gpt.model_inputs(image, "kick the ball") == (None, "kick the ball")
    # An image handed to the text baseline is withheld, as in its training, not refused.
    np.testing.assert_array_equal(gpt.generate_tokens(image, "kick the ball", max_tokens=5).codes,
                                  gpt.generate_tokens(None, "kick the ball", max_tokens=5).codes)
    text_settings = gpt.settings
    gpt.settings = dataclasses.replace(text_settings, modality="image")
    assert gpt.model_inputs(image, "kick the ball") == (image, NEUTRAL_INSTRUCTION)
    gpt.settings = text_settings
    gpt.save_pretrained(tmp_path / "gpt")
    service = GenerationService(ServerSettings(tmp_path / "gpt", allow_retarget=False))
    result = service.run(Image.fromarray(image), "kick the ball", max_tokens=5)
    np.testing.assert_array_equal(result.codes, gpt.generate_tokens(None, "kick the ball", max_tokens=5).codes)
    assert result.motion.num_frames > 0


def test_table_decodes_greedy_or_seeded_samples_and_counts_the_answers_that_ended(gpt, small_dataset,
                                                                                    load_benchmark):
    table = load_benchmark("generation_table")
    rows = table.test_rows(str(small_dataset), "ego_interaction", 4)
    greedy, _, ended = table.generate(gpt, rows, "text")
    expected = [gpt.generate_tokens(None, r["instruction"]) for r in rows]
    assert ended == np.mean([bool(a.ended) for a in expected])
    assert [m.num_frames for m in greedy] == [4 * len(a.codes) for a in expected]
    first, _, _ = table.generate(gpt, rows, "text", "sample")
    again, _, _ = table.generate(gpt, rows, "text", "sample")
    assert all(np.array_equal(a.trans, b.trans) for a, b in zip(first, again))  # seeded per batch
    assert any(a.num_frames != b.num_frames or not np.allclose(a.trans, b.trans) for a, b in zip(first, greedy))
