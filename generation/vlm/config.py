"""Qwen2.5-VL architectures for the motion generator: the real 3B shapes and a tiny CPU one.

    arch = GeneratorArch.preset("tiny")                 # or "qwen2.5-vl-3b", or replace(..., num_layers=1)
    hf_config = arch.hf_config(tokenizer)               # a transformers Qwen2_5_VLConfig

The HF config is derived from one validated dataclass, so the traps of a hand-written config are
checked once (REFERENCES.md, "Qwen2.5-VL with motion tokens"):
- the text rope is M-RoPE with ``mrope_section`` (temporal, height, width) summing to head_dim / 2,
  split in Qwen's proportion 1 : 1.5 : 1.5 ([16, 24, 24] for head_dim 128);
- ``vision out_hidden_size`` equals the text hidden size (the merger writes into the text embedding);
- ``fullatt_block_indexes`` lie below the vision depth (a reduced-depth 3B keeps the blocks that still
  exist, or its last block when none does, so full attention is never lost);
- the special token ids (image, video, vision start/end) and ``text_config.vocab_size`` come from the
  tokenizer, the rows never fewer than ``len(tokenizer)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from transformers import Qwen2_5_VLConfig

from generation.vlm.text_tokenizer import IMAGE_PAD, VIDEO_PAD, VISION_END, VISION_START

# Qwen2.5-VL's own ids (tokenizer.json of Qwen/Qwen2.5-VL-3B-Instruct), used when no tokenizer is given.
QWEN_TOKEN_IDS = {"image_token_id": 151655, "video_token_id": 151656, "vision_start_token_id": 151652,
                  "vision_end_token_id": 151653, "bos_token_id": 151643, "eos_token_id": 151645,
                  "pad_token_id": 151643}
QWEN_VOCAB_ROWS = 151_936


def mrope_section(head_dim: int) -> list[int]:
    """(temporal, height, width) rotary pairs summing to head_dim / 2, in Qwen's 1 : 1.5 : 1.5 split."""
    half = head_dim // 2
    t = half // 4
    h = (half - t) // 2
    return [t, h, half - t - h]


@dataclass(frozen=True)
class VisionArch:
    """The ViT tower and its 2x2 patch merger (Qwen2_5_VLVisionConfig)."""

    depth: int = 32
    hidden_size: int = 1280
    intermediate_size: int = 3420
    num_heads: int = 16
    patch_size: int = 14
    spatial_merge_size: int = 2
    temporal_patch_size: int = 2
    window_size: int = 112  # pixels a side of a window-attention window
    fullatt_block_indexes: tuple[int, ...] = (7, 15, 23, 31)
    tokens_per_second: int = 2

    def __post_init__(self) -> None:
        for name in ("depth", "hidden_size", "intermediate_size", "num_heads", "patch_size", "spatial_merge_size",
                     "temporal_patch_size", "window_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"VisionArch.{name} must be a positive integer, got {value!r}")
        if self.hidden_size % self.num_heads or (self.hidden_size // self.num_heads) % 4:
            raise ValueError("vision head_dim (hidden_size / num_heads) must be a multiple of 4 (2-D axial rope)")
        if self.window_size % (self.patch_size * self.spatial_merge_size):
            raise ValueError("vision window_size must be a multiple of patch_size * spatial_merge_size")
        if not self.fullatt_block_indexes or any(not 0 <= i < self.depth for i in self.fullatt_block_indexes):
            raise ValueError(f"fullatt_block_indexes {self.fullatt_block_indexes} must be non-empty and < depth "
                             f"{self.depth}")

    def with_depth(self, depth: int) -> VisionArch:
        """The same tower with ``depth`` blocks; full-attention blocks past it collapse onto the last block."""
        kept = tuple(i for i in self.fullatt_block_indexes if i < depth) or (depth - 1,)
        return dataclasses.replace(self, depth=depth, fullatt_block_indexes=kept)


@dataclass(frozen=True)
class GeneratorArch:
    """The language model (Qwen2_5_VLTextConfig) and its vision tower; defaults are Qwen2.5-VL-3B's."""

    hidden_size: int = 2048
    num_layers: int = 36
    num_heads: int = 16
    num_kv_heads: int = 2
    intermediate_size: int = 11008
    rope_theta: float = 1_000_000.0
    rms_norm_eps: float = 1e-6
    max_position_embeddings: int = 128_000
    tie_word_embeddings: bool = True  # the 3B checkpoint ties lm_head to the input embedding
    vision: VisionArch = field(default_factory=VisionArch)

    def __post_init__(self) -> None:
        if isinstance(self.vision, dict):  # from JSON
            object.__setattr__(self, "vision", VisionArch(**{**self.vision, "fullatt_block_indexes": tuple(
                self.vision.get("fullatt_block_indexes", VisionArch.fullatt_block_indexes))}))
        for name in ("hidden_size", "num_layers", "num_heads", "num_kv_heads", "intermediate_size",
                     "max_position_embeddings"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"GeneratorArch.{name} must be a positive integer, got {value!r}")
        if self.hidden_size % self.num_heads or self.num_heads % self.num_kv_heads:
            raise ValueError("hidden_size must divide by num_heads, and num_heads by num_kv_heads")
        if self.head_dim % 2 or self.head_dim < 8:
            raise ValueError(f"text head_dim {self.head_dim} must be even and >= 8 (M-RoPE's three sections)")
        if not self.rope_theta > 0:
            raise ValueError(f"rope_theta must be > 0, got {self.rope_theta}")

    @property
    def head_dim(self) -> int:
        return self.hidden_size // self.num_heads

    @classmethod
    def preset(cls, name: str) -> GeneratorArch:
        if name not in PRESETS:
            raise ValueError(f"unknown generator preset {name!r}; choose from {sorted(PRESETS)}")
        return PRESETS[name]

    def reduced(self, num_layers: int | None = None, vision_depth: int | None = None) -> GeneratorArch:
        """The same widths with fewer text layers and/or vision blocks (memory-light tests of real shapes)."""
        vision = self.vision if vision_depth is None else self.vision.with_depth(vision_depth)
        return dataclasses.replace(self, num_layers=num_layers or self.num_layers, vision=vision)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def hf_config(self, tokenizer=None, vocab_rows: int | None = None) -> Qwen2_5_VLConfig:
        """The transformers config; token ids from ``tokenizer`` (Qwen's own ids without one).

        ``vocab_rows`` (embedding rows) defaults to ``len(tokenizer)`` (151,936 without a tokenizer) and
        may exceed it, as Qwen's checkpoint does; fewer rows than the tokenizer has entries is an error.
        """
        ids = dict(QWEN_TOKEN_IDS) if tokenizer is None else token_ids(tokenizer)
        rows = vocab_rows if vocab_rows is not None else (QWEN_VOCAB_ROWS if tokenizer is None else len(tokenizer))
        if tokenizer is not None and rows < len(tokenizer):
            raise ValueError(f"vocab_rows {rows} is fewer than the tokenizer's {len(tokenizer)} entries")
        v = self.vision
        text = {
            "vocab_size": rows, "hidden_size": self.hidden_size, "intermediate_size": self.intermediate_size,
            "num_hidden_layers": self.num_layers, "num_attention_heads": self.num_heads,
            "num_key_value_heads": self.num_kv_heads, "hidden_act": "silu",
            "max_position_embeddings": self.max_position_embeddings, "rms_norm_eps": self.rms_norm_eps,
            "use_sliding_window": False, "max_window_layers": self.num_layers,
            "rope_parameters": {"rope_type": "default", "rope_theta": self.rope_theta,
                                "mrope_section": mrope_section(self.head_dim)},
            "bos_token_id": ids["bos_token_id"], "eos_token_id": ids["eos_token_id"],
            "pad_token_id": ids["pad_token_id"],
        }
        vision = {
            "depth": v.depth, "hidden_size": v.hidden_size, "intermediate_size": v.intermediate_size,
            "num_heads": v.num_heads, "hidden_act": "silu", "in_channels": 3, "patch_size": v.patch_size,
            "spatial_merge_size": v.spatial_merge_size, "temporal_patch_size": v.temporal_patch_size,
            "window_size": v.window_size, "fullatt_block_indexes": list(v.fullatt_block_indexes),
            "tokens_per_second": v.tokens_per_second, "out_hidden_size": self.hidden_size,
        }
        return Qwen2_5_VLConfig(text_config=text, vision_config=vision, image_token_id=ids["image_token_id"],
                                video_token_id=ids["video_token_id"],
                                vision_start_token_id=ids["vision_start_token_id"],
                                vision_end_token_id=ids["vision_end_token_id"],
                                tie_word_embeddings=self.tie_word_embeddings)


def token_ids(tokenizer) -> dict[str, int]:
    """The config's special token ids as ``tokenizer`` numbers them (Qwen's convention: bos = pad = endoftext)."""
    table = tokenizer.get_vocab()
    for token in (IMAGE_PAD, VIDEO_PAD, VISION_START, VISION_END):
        if token not in table:
            raise ValueError(f"the tokenizer lacks {token}")
    pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else table.get("<|endoftext|>")
    return {"image_token_id": table[IMAGE_PAD], "video_token_id": table[VIDEO_PAD],
            "vision_start_token_id": table[VISION_START], "vision_end_token_id": table[VISION_END],
            "bos_token_id": pad, "eos_token_id": tokenizer.eos_token_id, "pad_token_id": pad}


QWEN25_VL_3B = GeneratorArch()
# The CPU model: 2 text layers of width 64 (head_dim 16, M-RoPE [2, 3, 3]) and a 2-block ViT of width 64
# whose window (56 px = 2x2 merged tokens) is smaller than the images, so window attention is exercised.
# (Width 32 learnt no grounding in a first try, generation.vlm.grounding's docstring.)
TINY = GeneratorArch(hidden_size=64, num_layers=2, num_heads=4, num_kv_heads=2, intermediate_size=128,
                     max_position_embeddings=4096, tie_word_embeddings=False,
                     vision=VisionArch(depth=2, hidden_size=64, intermediate_size=128, num_heads=4, window_size=56,
                                       fullatt_block_indexes=(1,)))
PRESETS = {"qwen2.5-vl-3b": QWEN25_VL_3B, "tiny": TINY}
