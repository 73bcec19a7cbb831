"""Export a trained actor to ONNX with a manifest of everything a deployment must match.

The ONNX graph maps the 880-d ``policy`` observation (normalizer included) to the 29 joint
offsets. The manifest records the observation layout (every named slice), the action layout
(Unitree joint order), PD gains, default pose, action scales and bounds, and the control
rate, so that a robot-side runtime can check it feeds the layout the policy was trained on.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from agents.policies import CheckpointPolicy
from zerowbc_envs.robots import g1
from zerowbc_envs.robots.g1_data import default_joint_pos
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.utils.atomic import atomic_write_bytes

OBS_NAME = "policy"
ACTION_NAME = "action"


def manifest(policy: CheckpointPolicy, onnx_bytes: bytes) -> dict:
    gains = g1.actuator_gains()
    control_dt = TrackingEnvConfig().control_dt
    limits = np.array([g1_joint.range for g1_joint in (g1.JOINTS[n] for n in g1.JOINT_NAMES)])
    defaults = default_joint_pos()
    bound = np.maximum(np.abs(limits[:, 0] - defaults), np.abs(limits[:, 1] - defaults)) / gains.action_scale
    return {
        "format": "zerowbc.policy-manifest", "version": 1, "variant": policy.variant,
        "iteration": policy.iteration, "onnx_sha256": hashlib.sha256(onnx_bytes).hexdigest(),
        "input": {"name": OBS_NAME, "dim": policy.structure["policy"]["prev_actions"].stop,
                  "layout": {k: [s.start, s.stop] for k, s in policy.structure["policy"].items()},
                  "target_layout": {k: [s.start, s.stop] for k, s in policy.structure["target"].items()}},
        "output": {"name": ACTION_NAME, "dim": len(g1.JOINT_NAMES), "joint_order": list(g1.JOINT_NAMES),
                   "meaning": "q_target = default_joint_pos + action_scale * clip(action, -bound, bound)"},
        "control": {"dt": control_dt, "physics_dt": TrackingEnvConfig().physics_dt,
                    "kp": gains.kp.tolist(), "kd": gains.kd.tolist(), "effort_limit": gains.effort.tolist(),
                    "default_joint_pos": defaults.tolist(), "action_scale": gains.action_scale.tolist(),
                    "action_bound": bound.tolist()},
    }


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
        data = Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)
    onnx_path, manifest_path = out_dir / "policy.onnx", out_dir / "policy.json"
    atomic_write_bytes(onnx_path, data)
    atomic_write_bytes(manifest_path, json.dumps(manifest(policy, data), indent=2).encode())
    return onnx_path, manifest_path
