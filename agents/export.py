"""Export a trained actor to ONNX with a manifest of everything a deployment must match.

The ONNX graph maps the 880-d ``policy`` observation (normalizer included) to the 29 joint
offsets. The manifest (:mod:`agents.manifest`) records the observation layout and the meaning,
frame and convention of every term, the action layout (Unitree joint order), PD gains, default
pose, action scales and bounds, and the control rate. It is written twice: as ``policy.json`` and
inside ``policy.onnx`` (``metadata_props`` key :data:`METADATA_KEY`), so that the model file alone
is enough. The embedded copy lacks only ``onnx_sha256``, the hash of the file that holds it.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from agents.manifest import ACTION_NAME, OBS_NAME, build_manifest
from agents.policies import CheckpointPolicy
from zerowbc_envs.utils.atomic import atomic_write_bytes

METADATA_KEY = "zerowbc.manifest"
HASH_FIELD = "onnx_sha256"


def with_metadata(onnx_bytes: bytes, metadata: dict[str, Any]) -> bytes:
    """``onnx_bytes`` with ``metadata`` as JSON under :data:`METADATA_KEY` (replacing an older entry)."""
    import onnx

    model = onnx.load_from_string(onnx_bytes)
    props = {prop.key: prop.value for prop in model.metadata_props}
    onnx.helper.set_model_props(model, {**props, METADATA_KEY: json.dumps(metadata)})
    return model.SerializeToString()


def read_metadata(onnx_path: str | Path) -> dict[str, Any]:
    """The manifest embedded in an exported ONNX file (without its ``onnx_sha256``)."""
    import onnx

    path = Path(onnx_path)
    if not path.is_file():
        raise FileNotFoundError(f"no ONNX file at {path}")
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as error:  # protobuf's decode errors have no common base worth naming
        raise ValueError(f"{path} is not an ONNX model ({type(error).__name__})") from error
    for prop in model.metadata_props:
        if prop.key == METADATA_KEY:
            return json.loads(prop.value)
    raise ValueError(f"{onnx_path} holds no {METADATA_KEY!r} metadata; export it with `zerowbc export`")


def export(checkpoint: str | Path, out_dir: str | Path) -> tuple[Path, Path]:
    policy = CheckpointPolicy(checkpoint)
    out_dir = Path(out_dir)
    dim = policy.structure["policy"]["prev_actions"].stop
    example = torch.zeros(1, dim)
    fd, tmp = tempfile.mkstemp(suffix=".onnx")
    os.close(fd)
    try:
        torch.onnx.export(policy.module, (example,), tmp, input_names=[OBS_NAME], output_names=[ACTION_NAME],
                          dynamic_axes={OBS_NAME: {0: "batch"}, ACTION_NAME: {0: "batch"}}, dynamo=False)
        graph = Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)
    embedded = build_manifest(policy)
    data = with_metadata(graph, embedded)
    onnx_path, manifest_path = out_dir / "policy.onnx", out_dir / "policy.json"
    atomic_write_bytes(onnx_path, data)
    full = {**embedded, HASH_FIELD: hashlib.sha256(data).hexdigest()}
    atomic_write_bytes(manifest_path, json.dumps(full, indent=2).encode())
    return onnx_path, manifest_path
