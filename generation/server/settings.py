"""ServerSettings: what the generation server loads and the limits it enforces, validated once."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

MIB = 1 << 20
# Multipart framing, part headers and the text fields on top of the image (500 characters are at most
# 2 kB of UTF-8): a body larger than the image limit plus this is refused before it is parsed.
FORM_OVERHEAD_BYTES = 64 << 10


@dataclass(frozen=True)
class ServerSettings:
    """The generation server's configuration (``zerowbc serve`` flags map onto these fields)."""

    generator: str | os.PathLike  # a generator folder (config.json, generator.json, motion_tokenizer/)
    max_image_bytes: int = 4 * MIB  # an egocentric PNG at 240x320 is ~30 kB; 4 MiB leaves room for big JPEGs
    max_image_side: int = 2048  # pixels, either side, checked from the header before decoding
    max_instruction_chars: int = 500
    max_tokens_cap: int = 150  # a request's max_tokens may not exceed this (150 codes = 20 s of motion)
    rate_per_s: float = 5.0  # sustained requests a second per client host; 0 turns the limit off
    rate_burst: int = 10  # requests a client may send at once before the rate applies
    allow_retarget: bool = True  # retarget=true requests run the G1 IK here (about 1 s of CPU per 10 s clip)
    device: str = "cpu"  # torch device of the generator

    def __post_init__(self) -> None:
        folder = Path(self.generator)
        if not folder.is_dir():
            raise ValueError(f"generator folder not found: {folder} (pass a folder saved by MotionGenerator, "
                             f"such as checkpoints/generator_tiny_cpu)")
        if not (folder / "config.json").is_file():
            raise ValueError(f"{folder} is not a generator folder: it has no config.json")
        object.__setattr__(self, "generator", folder)
        for name in ("max_image_bytes", "max_image_side", "max_instruction_chars", "max_tokens_cap", "rate_burst"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"ServerSettings.{name} must be a positive integer, got {value!r}")
        rate = self.rate_per_s
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate < 0:
            raise ValueError(f"ServerSettings.rate_per_s must be a finite number >= 0 (0: no limit), got {rate!r}")
        if not isinstance(self.allow_retarget, bool):
            raise ValueError(f"ServerSettings.allow_retarget must be a bool, got {self.allow_retarget!r}")
        if not isinstance(self.device, str) or not self.device:
            raise ValueError(f"ServerSettings.device must be a torch device name, got {self.device!r}")

    @property
    def model_name(self) -> str:
        return Path(self.generator).name

    @property
    def rate_limited(self) -> bool:
        return self.rate_per_s > 0

    @property
    def max_body_bytes(self) -> int:
        return self.max_image_bytes + FORM_OVERHEAD_BYTES
