"""Fixtures of the generator tests: a BPE tokenizer of instruction-like text, the tiny VQ-VAE, tiny generators."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from generation.tokenizer.config import TokenizerConfig
from generation.tokenizer.model import MotionVQVAE
from generation.vlm.config import GeneratorArch
from generation.vlm.model import MotionGenerator
from generation.vlm.text_tokenizer import train_text_tokenizer

CORPUS = [
    "walk to the sofa and sit down", "sit on the sofa", "pick up the box and carry it to the table",
    "move the box next to the wall", "kick the ball", "kick the ball forward", "walk around the obstacle",
    "step over the obstacle and keep walking", "just stand there", "wave with your right hand",
    "turn left and walk forward", "go to the box and lift it",
]


def make_text_tokenizer(codebook_size: int | None = None):
    return train_text_tokenizer(CORPUS, vocab_size=512, codebook_size=codebook_size)


def make_motion_tokenizer(seed: int = 0) -> MotionVQVAE:
    torch.manual_seed(seed)
    return MotionVQVAE(TokenizerConfig.preset("tiny")).eval()


def make_generator(seed: int = 0, vocab_rows: int | None = None) -> MotionGenerator:
    """A randomly initialised tiny generator (64 motion codes)."""
    motion_tokenizer = make_motion_tokenizer(seed)
    torch.manual_seed(seed)
    return MotionGenerator.from_config(GeneratorArch.preset("tiny"), make_text_tokenizer(), motion_tokenizer,
                                       vocab_rows=vocab_rows)


def random_image(seed: int = 0, size: tuple[int, int] = (56, 72)) -> Image.Image:
    rng = np.random.default_rng(seed)
    return Image.fromarray(rng.integers(0, 256, (*size, 3), dtype=np.uint8))


@pytest.fixture
def generator() -> MotionGenerator:
    return make_generator()


@pytest.fixture
def image() -> Image.Image:
    return random_image()


# Factories as fixtures: with --import-mode=importlib a test module cannot import this conftest.
@pytest.fixture
def new_generator():
    return make_generator


@pytest.fixture
def new_text_tokenizer():
    return make_text_tokenizer


@pytest.fixture
def new_motion_tokenizer():
    return make_motion_tokenizer


@pytest.fixture
def new_image():
    return random_image


@pytest.fixture(scope="session")
def vqvae_dir(tmp_path_factory):
    """A saved tiny VQ-VAE folder (random weights), what the trainers take as --motion-tokenizer."""
    path = tmp_path_factory.mktemp("vqvae") / "tiny"
    make_motion_tokenizer(0).save_pretrained(str(path))
    return path
