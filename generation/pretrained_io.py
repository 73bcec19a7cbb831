"""Model folders in the Hugging Face layout, with no pickle: ``config.json`` and ``model.safetensors``.

    write_folder(directory, {"format": ..., "version": ..., "config": {...}}, model.state_dict())
    model = read_folder(directory, build)   # build(config_doc) -> an untrained module of that config

The folder is written into a temporary sibling and renamed into place, so a reader never sees a
half-written model and an interrupted save leaves the old one intact. Reading checks every tensor's
name, shape and dtype against the module ``build`` returns before loading; any problem is one
ValueError line naming the folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from zerowbc_envs.utils.atomic import current_umask

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
MAX_CONFIG_BYTES = 1 << 20

M = TypeVar("M", bound=torch.nn.Module)


def write_folder(directory: str | os.PathLike, doc: dict[str, Any], state: dict[str, torch.Tensor]) -> Path:
    with atomic_folder(directory) as tmp:
        (tmp / CONFIG_NAME).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
        tensors = {k: v.detach().cpu().contiguous() for k, v in state.items()}
        save_file(tensors, str(tmp / WEIGHTS_NAME), metadata={"format": str(doc.get("format", ""))})
    return Path(directory)


@contextlib.contextmanager
def atomic_folder(directory: str | os.PathLike) -> Iterator[Path]:
    """A temporary sibling of ``directory`` to fill; it replaces ``directory`` when the block ends, and is
    removed instead when the block raises (the old folder stays intact)."""
    target = Path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    try:
        yield tmp
        # The usual permissions (umask), not mkdtemp's private 0700 or the 0600 safetensors writes with.
        mask = current_umask()
        for path in tmp.rglob("*"):
            os.chmod(path, (0o777 if path.is_dir() else 0o666) & ~mask)
        os.chmod(tmp, 0o777 & ~mask)
        replace_folder(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def replace_folder(tmp: Path, target: Path) -> None:
    """Rename the finished folder ``tmp`` onto ``target``, replacing what is there."""
    # A directory cannot be renamed over a non-empty one: move the old one aside first.
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".old"))
        os.replace(target, old / "prev")
    os.replace(tmp, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def read_config(directory: str | os.PathLike) -> dict[str, Any]:
    path = Path(directory) / CONFIG_NAME
    if not path.is_file():
        raise ValueError(f"{directory}: no {CONFIG_NAME}; not a model folder")
    if path.stat().st_size > MAX_CONFIG_BYTES:
        raise ValueError(f"{path}: config is larger than {MAX_CONFIG_BYTES} bytes")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: invalid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: not a JSON object")
    return doc


def read_folder(directory: str | os.PathLike, build: Callable[[dict[str, Any]], M]) -> M:
    model = build(read_config(directory))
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
    return model
