"""Fixtures of the generation tests: a small built dataset (built once per session) and one torch thread."""

from __future__ import annotations

import pytest
import torch

from generation.data.dataset import BuildConfig, build

SMALL = BuildConfig(seed=11, ego_interaction=8, ego_general=8, text_only=16, zero_shot=2, image_size=(56, 72),
                    shard_size=16)


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("small_dataset") / "ds"
    build(out, SMALL, workers=1)
    return out


@pytest.fixture(autouse=True)
def one_torch_thread():
    # Small models gain nothing from threads, and on shared cores OpenMP spinning made them 30x slower.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
