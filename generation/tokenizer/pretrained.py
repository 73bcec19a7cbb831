"""save_pretrained / load_pretrained: a tokenizer folder in the Hugging Face layout, no pickle.

    <dir>/config.json        {"format": "zerowbc-motion-vqvae", "version": 1, "config": {...}}
    <dir>/model.safetensors  weights, codebook and its EMA state, normalizer mean/std

Written atomically and checked tensor by tensor on load (generation.pretrained_io).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from generation.pretrained_io import CONFIG_NAME, WEIGHTS_NAME, read_config, read_folder, write_folder
from generation.tokenizer.config import TokenizerConfig

FORMAT = "zerowbc-motion-vqvae"
VERSION = 1

__all__ = ["CONFIG_NAME", "WEIGHTS_NAME", "load_config", "load_pretrained", "save_pretrained"]


def save_pretrained(model: torch.nn.Module, directory: str | os.PathLike) -> Path:
    """Write ``model`` (a MotionVQVAE) to ``directory``, replacing what is there."""
    return write_folder(directory, {"format": FORMAT, "version": VERSION, "config": model.config.to_dict()},
                        model.state_dict())


def _config(doc: dict, directory: str | os.PathLike) -> TokenizerConfig:
    path = Path(directory) / CONFIG_NAME
    if doc.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} config")
    if doc.get("version") != VERSION:
        raise ValueError(f"{path}: unsupported version {doc.get('version')!r} (expected {VERSION})")
    try:
        return TokenizerConfig.from_dict(doc.get("config"))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def load_config(directory: str | os.PathLike) -> TokenizerConfig:
    return _config(read_config(directory), directory)


def load_pretrained(directory: str | os.PathLike, device: str | torch.device = "cpu"):
    """The MotionVQVAE saved in ``directory``, in eval mode on ``device``."""
    from generation.tokenizer.model import MotionVQVAE

    return read_folder(directory, lambda doc: MotionVQVAE(_config(doc, directory))).to(device).eval()
