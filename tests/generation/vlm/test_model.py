"""MotionGenerator: the fine-tuning split of trainable parameters, save/reload (tiny and real 3B shapes)."""

from __future__ import annotations

import json

import pytest
import torch
from transformers import Qwen2_5_VLForConditionalGeneration
from transformers.initialization import no_init_weights

from generation.tokenizer.config import TokenizerConfig
from generation.tokenizer.model import MotionVQVAE
from generation.vlm.config import GeneratorArch
from generation.vlm.model import GeneratorSettings, MotionGenerator, parameter_counts


def numel(module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_only_the_language_model_embeddings_and_head_train(generator):
    model = generator.model
    counts = generator.freeze_vision()
    decoder_layers = sum(numel(layer) for layer in model.model.language_model.layers)
    embed = numel(model.model.language_model.embed_tokens)
    final_norm = numel(model.model.language_model.norm)
    head = numel(model.lm_head)  # the tiny model's head is untied
    assert model.lm_head.weight is not model.get_input_embeddings().weight
    assert counts["trainable"] == decoder_layers + embed + final_norm + head
    assert counts["frozen"] == numel(model.model.visual) == counts["vision"]
    assert counts["total"] == numel(model) == counts["trainable"] + counts["frozen"]
    for name, p in model.named_parameters():
        assert p.requires_grad == (not name.startswith("model.visual.")), name
    # The tiny architecture's size, stated: ~0.36 M parameters with 64 motion codes, 0.24 M of them the tower.
    assert 300_000 < counts["total"] < 420_000 and 200_000 < counts["vision"] < 280_000


def test_tiny_generator_saves_and_reloads_identically(generator, image, tmp_path, new_motion_tokenizer):
    generator.settings = GeneratorSettings(max_pixels=112 * 112, min_pixels=784, max_tokens=9)
    generator.save_pretrained(tmp_path / "gen")
    names = {p.name for p in (tmp_path / "gen").iterdir()}
    assert {"config.json", "model.safetensors", "tokenizer.json", "preprocessor_config.json", "generator.json",
            "motion_tokenizer"} <= names
    again = MotionGenerator.from_pretrained(tmp_path / "gen")
    assert again.settings == generator.settings and again.vocab == generator.vocab
    batch = generator.collate([generator.sample("walk to the sofa", image, codes=[1, 2]),
                               generator.sample("kick the ball", None, codes=[3])])
    with torch.no_grad():
        assert torch.equal(generator.forward(batch).logits, again.forward(batch).logits)
    assert again.generate_tokens(image, "walk to the sofa").codes.tolist() == \
        generator.generate_tokens(image, "walk to the sofa").codes.tolist()
    for a, b in zip(generator.motion_tokenizer.state_dict().values(), again.motion_tokenizer.state_dict().values()):
        assert torch.equal(a, b)
    # Saving over an existing folder replaces it; a VQ-VAE of another codebook or a foreign
    # generator.json is refused.
    again.save_pretrained(tmp_path / "gen")
    other = MotionVQVAE(TokenizerConfig(width=8, code_dim=8, codebook_size=32, depth=1))
    with pytest.raises(ValueError, match="trained on 64 motion codes"):
        MotionGenerator.from_pretrained(tmp_path / "gen", motion_tokenizer=other)
    (tmp_path / "gen" / "generator.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="not a zerowbc-motion-generator"):
        MotionGenerator.from_pretrained(tmp_path / "gen")
    with pytest.raises(ValueError, match="no config.json"):
        MotionGenerator.from_pretrained(tmp_path / "missing", motion_tokenizer=new_motion_tokenizer())


def cheap_random_model(config, used_rows: int, dtype: torch.dtype) -> Qwen2_5_VLForConditionalGeneration:
    """A model of ``config`` with seeded random weights, filled quickly.

    HF's own init draws every weight twice (torch's default init, then its normal_), ~25 s for the
    446 M parameters here on one busy core. Instead: one seeded block of noise tiled over each matrix,
    norms at 1, and the embedding random only on the rows a tokenizer uses (the rest zero, like unused
    checkpoint rows); the logits still depend on every weight.
    """
    with no_init_weights():
        model = Qwen2_5_VLForConditionalGeneration._from_config(config, dtype=dtype)
    model.tie_weights()
    generator = torch.Generator().manual_seed(0)
    block = (torch.randn(1_000_003, generator=generator) * 0.02).to(dtype)
    embedding = model.get_input_embeddings().weight
    with torch.no_grad():
        for name, p in model.named_parameters():
            if p is embedding:
                p[:used_rows] = torch.randn(used_rows, p.shape[1], generator=generator).to(dtype) * 0.02
                p[used_rows:] = 0
            elif p.ndim == 1 and ("norm" in name or "ln_q" in name):
                p.fill_(1.0)
            else:
                flat = p.view(-1)
                for start in range(0, flat.numel(), block.numel()):
                    n = min(block.numel(), flat.numel() - start)
                    flat[start:start + n] = block[:n]
    return model.eval()


def test_real_3b_shapes_load_add_motion_tokens_save_and_reload(tmp_path, new_text_tokenizer, new_motion_tokenizer,
                                                               new_image):
    """A plain Qwen2.5-VL folder of the 3B widths (1 text layer, 1 vision block; 151,936 rows, tied head)
    goes through the real load path: motion tokens added to its tokenizer, rows kept, saved, reloaded."""
    tokenizer = new_text_tokenizer()  # no motion tokens yet, far fewer entries than the 151,936 rows
    config = GeneratorArch.preset("qwen2.5-vl-3b").reduced(num_layers=1, vision_depth=1).hf_config(
        tokenizer, vocab_rows=151_936)
    model = cheap_random_model(config, used_rows=len(tokenizer), dtype=torch.bfloat16)
    base = tmp_path / "qwen"
    model.save_pretrained(base)
    tokenizer.save_pretrained(base)
    (base / "preprocessor_config.json").write_text(json.dumps({
        "min_pixels": 3136, "max_pixels": 12845056, "patch_size": 14, "temporal_patch_size": 2, "merge_size": 2,
        "image_processor_type": "Qwen2VLImageProcessor", "processor_class": "Qwen2_5_VLProcessor"}))
    del model

    gen = MotionGenerator.from_pretrained(base, motion_tokenizer=new_motion_tokenizer())
    assert gen.model.dtype == torch.bfloat16 and gen.settings.max_pixels == 12845056
    assert gen.vocab.start_id == len(tokenizer) and gen.model.config.text_config.vocab_size == 151_936
    assert gen.model.get_input_embeddings().weight.shape == (151_936, 2048)  # not shrunk to len(tokenizer)
    assert gen.model.lm_head.weight is gen.model.get_input_embeddings().weight
    counts = parameter_counts(gen.model)
    assert counts["lm_head"] == 0 and counts["language_model"] == numel(gen.model.model.language_model)

    gen.save_pretrained(tmp_path / "gen")
    again = MotionGenerator.from_pretrained(tmp_path / "gen")
    assert again.vocab == gen.vocab and again.model.get_input_embeddings().weight.shape == (151_936, 2048)
    batch = gen.collate([gen.sample("walk to the sofa", new_image(), codes=[1, 2])])
    with torch.no_grad():
        before, after = gen.forward(batch), again.forward(batch)
    assert torch.isfinite(before.loss) and torch.equal(before.logits, after.logits)
