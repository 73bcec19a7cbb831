"""Load a saved motion generator of either kind by what its folder says it is.

    generator = load_generator("checkpoints/generator_tiny_cpu")   # MotionGenerator or TextMotionGPT

A folder whose generator.json has the text baseline's format is a :class:`TextMotionGPT`; anything else
(a saved MotionGenerator, or a plain Qwen2.5-VL folder given a motion tokenizer) is a
:class:`MotionGenerator`. Keyword arguments go to the class's ``from_pretrained``.
"""

from __future__ import annotations

import os
from pathlib import Path

from generation.vlm import text_gpt
from generation.vlm.model import SETTINGS_NAME, MotionGenerator, read_json_file
from generation.vlm.motion_lm import MotionTokenLM


def load_generator(directory: str | os.PathLike, **kwargs) -> MotionTokenLM:
    path = Path(directory) / SETTINGS_NAME
    doc = read_json_file(path) if path.is_file() else None
    if isinstance(doc, dict) and doc.get("format") == text_gpt.FORMAT:
        return text_gpt.TextMotionGPT.from_pretrained(directory, **kwargs)
    return MotionGenerator.from_pretrained(directory, **kwargs)
