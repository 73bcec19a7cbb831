"""save_pretrained / load_pretrained: a tokenizer folder in the Hugging Face layout, no pickle.

    <dir>/config.json        {"format": "zerowbc-motion-vqvae", "version": 1, "config": {...}}
    <dir>/model.safetensors  weights, codebook and its EMA state, normalizer mean/std

The folder is written into a temporary sibling and renamed into place, so a reader never sees a
half-written tokenizer and an interrupted save leaves the old one intact. Loading checks every
tensor's name and shape against the config's model before reading its data; any problem is one
ValueError line naming the folder.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from generation.tokenizer.config import TokenizerConfig

FORMAT = "zerowbc-motion-vqvae"
VERSION = 1
CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
MAX_CONFIG_BYTES = 1 << 20


def save_pretrained(model: torch.nn.Module, directory: str | os.PathLike) -> Path:
    """Write ``model`` (a MotionVQVAE) to ``directory``, replacing what is there."""
    target = Path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    try:
        doc = {"format": FORMAT, "version": VERSION, "config": model.config.to_dict()}
        (tmp / CONFIG_NAME).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
        state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
        save_file(state, str(tmp / WEIGHTS_NAME), metadata={"format": FORMAT, "version": str(VERSION)})
        os.chmod(tmp, 0o755)
        old = None
        if target.exists():
            # A directory cannot be renamed over a non-empty one: move the old aside first.
            old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".old"))
            os.replace(target, old / "prev")
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def load_config(directory: str | os.PathLike) -> TokenizerConfig:
    path = Path(directory) / CONFIG_NAME
    if not path.is_file():
        raise ValueError(f"{directory}: no {CONFIG_NAME}; not a tokenizer folder")
    if path.stat().st_size > MAX_CONFIG_BYTES:
        raise ValueError(f"{path}: config is larger than {MAX_CONFIG_BYTES} bytes")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: invalid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} config")
    if doc.get("version") != VERSION:
        raise ValueError(f"{path}: unsupported version {doc.get('version')!r} (expected {VERSION})")
    try:
        return TokenizerConfig.from_dict(doc.get("config"))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def load_pretrained(directory: str | os.PathLike, device: str | torch.device = "cpu"):
    """The MotionVQVAE saved in ``directory``, in eval mode on ``device``."""
    from generation.tokenizer.model import MotionVQVAE

    config = load_config(directory)
    model = MotionVQVAE(config)
    expected = model.state_dict()
    path = Path(directory) / WEIGHTS_NAME
    if not path.is_file():
        raise ValueError(f"{directory}: no {WEIGHTS_NAME}")
    state: dict[str, torch.Tensor] = {}
    try:
        with safe_open(str(path), framework="pt") as handle:
            keys = set(handle.keys())
            if keys != set(expected):
                missing, extra = sorted(set(expected) - keys), sorted(keys - set(expected))
                raise ValueError(
                    f"{path}: tensors do not match the config (missing {missing[:3]}, unexpected {extra[:3]})"
                )
            for key, ref in expected.items():
                shape = tuple(handle.get_slice(key).get_shape())
                if shape != tuple(ref.shape):
                    raise ValueError(f"{path}: tensor {key} has shape {shape}, the config needs {tuple(ref.shape)}")
            for key in expected:
                state[key] = handle.get_tensor(key)
    except ValueError:
        raise
    except Exception as exc:  # safetensors raises its own error types for corrupt headers
        raise ValueError(f"{path}: unreadable safetensors file ({type(exc).__name__}: {exc})") from None
    for key, ref in expected.items():
        if state[key].dtype != ref.dtype:
            raise ValueError(f"{path}: tensor {key} has dtype {state[key].dtype}, expected {ref.dtype}")
    model.load_state_dict(state)
    return model.to(device).eval()
