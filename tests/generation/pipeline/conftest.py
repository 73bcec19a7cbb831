"""Fixtures of the pipeline tests: one offscreen renderer and the shipped generator, per module."""

from __future__ import annotations

from pathlib import Path

import pytest

from generation.data.render import EgoRenderer
from generation.vlm.model import MotionGenerator

SHIPPED = Path(__file__).resolve().parents[3] / "checkpoints" / "generator_tiny_cpu"


@pytest.fixture(scope="module")
def renderer():
    with EgoRenderer() as r:
        yield r


@pytest.fixture(scope="module")
def generator():
    return MotionGenerator.from_pretrained(SHIPPED)
