"""The inputs a generator sees: image and text, text only, or image only (the paper's modality ablation).

    image, text = ablate(image, instruction, "image")   # -> (image, NEUTRAL_INSTRUCTION)

A model trained on one modality records it (GeneratorSettings.modality); a model can also have an
input withheld at inference only, which is a different experiment from training a model per input.
"""

from __future__ import annotations

from typing import Any

MODALITIES: tuple[str, ...] = ("image_text", "text", "image")
# The image-only rows replace every instruction by this one sentence (the prompt needs some text).
NEUTRAL_INSTRUCTION = "do what the scene in front of you calls for"


def check_modality(modality: str) -> str:
    if modality not in MODALITIES:
        raise ValueError(f"modality must be one of {list(MODALITIES)}, got {modality!r}")
    return modality


def ablate(image: Any, instruction: str, modality: str) -> tuple[Any, str]:
    """What a generator sees of (image or None, instruction) under ``modality``."""
    check_modality(modality)
    return (None if modality == "text" else image), (NEUTRAL_INSTRUCTION if modality == "image" else instruction)
