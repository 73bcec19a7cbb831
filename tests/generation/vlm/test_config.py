"""Generator architectures: the tiny CPU config's consistency and the 3B preset against Qwen's published config."""

from __future__ import annotations

import dataclasses

import pytest
from transformers import Qwen2_5_VLConfig

from generation.vlm.config import GeneratorArch, VisionArch, mrope_section, token_ids

# config.json of Qwen/Qwen2.5-VL-3B-Instruct as published (the flat pre-v5 layout).
QWEN25_VL_3B_CONFIG = {
    "architectures": ["Qwen2_5_VLForConditionalGeneration"], "attention_dropout": 0.0, "bos_token_id": 151643,
    "eos_token_id": 151645, "vision_start_token_id": 151652, "vision_end_token_id": 151653,
    "vision_token_id": 151654, "image_token_id": 151655, "video_token_id": 151656, "hidden_act": "silu",
    "hidden_size": 2048, "initializer_range": 0.02, "intermediate_size": 11008, "max_position_embeddings": 128000,
    "max_window_layers": 70, "model_type": "qwen2_5_vl", "num_attention_heads": 16, "num_hidden_layers": 36,
    "num_key_value_heads": 2, "rms_norm_eps": 1e-06, "rope_theta": 1000000.0, "sliding_window": 32768,
    "tie_word_embeddings": True, "torch_dtype": "bfloat16", "use_cache": True, "use_sliding_window": False,
    "vision_config": {"depth": 32, "hidden_act": "silu", "hidden_size": 1280, "intermediate_size": 3420,
                      "num_heads": 16, "in_chans": 3, "out_hidden_size": 2048, "patch_size": 14,
                      "spatial_merge_size": 2, "spatial_patch_size": 14, "window_size": 112,
                      "fullatt_block_indexes": [7, 15, 23, 31], "tokens_per_second": 2, "temporal_patch_size": 2},
    "rope_scaling": {"type": "mrope", "mrope_section": [16, 24, 24]}, "vocab_size": 151936,
}
TEXT_FIELDS = ("vocab_size", "hidden_size", "intermediate_size", "num_hidden_layers", "num_attention_heads",
               "num_key_value_heads", "rms_norm_eps", "hidden_act", "max_position_embeddings")
VISION_FIELDS = ("depth", "hidden_size", "intermediate_size", "num_heads", "out_hidden_size", "patch_size",
                 "spatial_merge_size", "temporal_patch_size", "window_size", "fullatt_block_indexes",
                 "tokens_per_second")


def test_3b_preset_matches_the_published_config():
    ours = GeneratorArch.preset("qwen2.5-vl-3b").hf_config()
    theirs = Qwen2_5_VLConfig(**QWEN25_VL_3B_CONFIG)
    for name in TEXT_FIELDS:
        assert getattr(ours.text_config, name) == getattr(theirs.text_config, name), name
    def plain(value):  # tuples (ours) and lists (JSON) compare equal
        return list(value) if isinstance(value, (list, tuple)) else value

    for name in VISION_FIELDS:
        assert plain(getattr(ours.vision_config, name)) == plain(getattr(theirs.vision_config, name)), name
    for key in ("rope_theta", "mrope_section"):
        assert ours.text_config.rope_parameters[key] == theirs.text_config.rope_parameters[key], key
    for key in ("image_token_id", "video_token_id", "vision_start_token_id", "vision_end_token_id",
                "tie_word_embeddings"):
        assert getattr(ours, key) == getattr(theirs, key), key


def test_tiny_config_is_consistent_with_its_tokenizer(new_text_tokenizer):
    tokenizer = new_text_tokenizer(codebook_size=64)
    arch = GeneratorArch.preset("tiny")
    cfg = arch.hf_config(tokenizer)
    text, vision = cfg.text_config, cfg.vision_config
    assert sum(text.rope_parameters["mrope_section"]) == arch.head_dim // 2
    assert vision.out_hidden_size == text.hidden_size
    assert all(0 <= i < vision.depth for i in vision.fullatt_block_indexes)
    assert text.vocab_size == len(tokenizer)
    ids = token_ids(tokenizer)
    assert (cfg.image_token_id, cfg.video_token_id, cfg.vision_start_token_id, cfg.vision_end_token_id) == (
        ids["image_token_id"], ids["video_token_id"], ids["vision_start_token_id"], ids["vision_end_token_id"])
    with pytest.raises(ValueError, match="fewer than"):
        arch.hf_config(tokenizer, vocab_rows=len(tokenizer) - 1)


def test_reduced_depth_and_validation():
    arch = GeneratorArch.preset("qwen2.5-vl-3b")
    assert arch.reduced(1, 1).vision.fullatt_block_indexes == (0,)
    assert arch.reduced(4, 16).vision.fullatt_block_indexes == (7, 15)
    assert arch.reduced(4, 16).num_layers == 4 and arch.reduced(4, 16).hidden_size == 2048
    assert mrope_section(128) == [16, 24, 24] and mrope_section(16) == [2, 3, 3]
    with pytest.raises(ValueError, match="< depth"):
        VisionArch(depth=2, fullatt_block_indexes=(3,))
    with pytest.raises(ValueError, match="divide"):
        dataclasses.replace(arch, num_heads=3)
    with pytest.raises(ValueError, match="unknown generator preset"):
        GeneratorArch.preset("7b")
