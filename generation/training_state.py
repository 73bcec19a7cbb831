"""Training checkpoints of the generation models as one safetensors file: tensors plus JSON, never pickle.

    save_state(path, format="zerowbc.tokenizer-train", tensors={...}, meta={...})
    tensors, meta = load_state(path, format="zerowbc.tokenizer-train")

The file's tensors are the model's state dict (``model/...``), the optimizer's per-parameter state
(``optim/<index>/<name>``) and any extra tensors (``rng/torch``); ``meta`` (JSON in the safetensors
header) holds the step, the history, the optimizer's hyper-parameters and the numpy RNG state.
A user's checkpoint file is data only: reading one cannot run code. The file is written to a
temporary sibling and renamed, so a kill leaves either the old or the new checkpoint.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from zerowbc_envs.utils.atomic import atomic_path

META_KEY = "zerowbc_state"
MAX_META_BYTES = 64 << 20


class StateError(ValueError):
    """A checkpoint that is missing, corrupt, of another kind or does not fit the model."""


def save_state(path: str | os.PathLike, format: str, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    doc = json.dumps({"format": format, **meta}, sort_keys=True)
    flat = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    with atomic_path(path) as tmp:
        save_file(flat, str(tmp), metadata={META_KEY: doc})
    return Path(path)


def load_state(path: str | os.PathLike, format: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        with safe_open(str(path), framework="pt") as handle:
            header = handle.metadata() or {}
            tensors = {key: handle.get_tensor(key) for key in handle.keys()}
    except Exception as error:  # safetensors raises its own types for corrupt headers
        raise StateError(f"{path}: not a readable checkpoint ({type(error).__name__}: {error})") from None
    raw = header.get(META_KEY)
    if raw is None or len(raw) > MAX_META_BYTES:
        raise StateError(f"{path}: not a ZeroWBC training checkpoint (no {META_KEY} metadata)")
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as error:
        raise StateError(f"{path}: corrupt checkpoint metadata ({error})") from None
    if not isinstance(meta, dict) or meta.get("format") != format:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise StateError(f"{path}: a {found!r} checkpoint, expected {format!r}")
    return tensors, meta


def optimizer_state(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """An optimizer's state dict split into tensors (``optim/<i>/<name>``) and JSON (its param groups)."""
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for index, values in state["state"].items():
        for name, value in values.items():
            if torch.is_tensor(value):
                tensors[f"optim/{index}/{name}"] = value
            else:
                scalars.setdefault(str(index), {})[name] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def load_optimizer_state(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor],
                         meta: dict[str, Any], where: str) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("optim/"):
            _, index, name = key.split("/", 2)
            state.setdefault(int(index), {})[name] = value
    for index, values in meta.get("scalars", {}).items():
        state.setdefault(int(index), {}).update(values)
    groups = meta.get("param_groups")
    ours = optimizer.state_dict()["param_groups"]
    if not isinstance(groups, list) or [len(g.get("params", [])) for g in groups] != [len(g["params"]) for g in ours]:
        raise StateError(f"{where}: the optimizer state does not match the model's parameters")
    try:
        optimizer.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError, RuntimeError) as error:
        raise StateError(f"{where}: the optimizer state does not fit ({error})") from None


def load_module_state(module: torch.nn.Module, tensors: dict[str, torch.Tensor], prefix: str, where: str) -> None:
    """Load ``prefix``-ed tensors into ``module``, checking names and shapes first (one clear error)."""
    expected = module.state_dict()
    found = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
    if set(found) != set(expected):
        missing, extra = sorted(set(expected) - set(found)), sorted(set(found) - set(expected))
        raise StateError(f"{where}: the checkpoint's model does not match the config "
                         f"(missing {missing[:3]}, unexpected {extra[:3]})")
    for key, ref in expected.items():
        if found[key].shape != ref.shape or found[key].dtype != ref.dtype:
            raise StateError(f"{where}: tensor {key} is {tuple(found[key].shape)} {found[key].dtype}, "
                             f"the config needs {tuple(ref.shape)} {ref.dtype}")
    module.load_state_dict(found)


def saved_run_config(out_dir: str | os.PathLike, checkpoint_name: str, state_format: str,
                     from_dict: Callable[[dict], Any]) -> Any:
    """The config a run folder's checkpoint stored, rebuilt with ``from_dict``; a bad one is a StateError."""
    _, meta = load_state(Path(out_dir) / checkpoint_name, state_format)
    try:
        return from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as error:
        raise StateError(f"{out_dir}: the checkpoint's config is invalid ({error})") from None
