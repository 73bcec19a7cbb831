"""The deployment manifest of an exported policy: everything a robot-side runtime must reproduce.

A runtime that reads only this JSON (and the robot's state, and the reference motion) can build the
880-d ``policy`` observation and turn the ONNX output into PD targets: the observation layout, the
frames and conventions of every term, the reference frames each target slot holds, the normalizer
inside the graph, the joint order, default pose, gains and action scales. Every value is derived
from the constants the environment runs on (``zerowbc_envs.tasks.tracking``), not copied by hand;
``tests/agents/test_manifest.py`` rebuilds the environment's observation from the manifest alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.policies import CheckpointPolicy
from zerowbc_envs.motion.clip import G_INTER_LAYOUT
from zerowbc_envs.robots import g1
from zerowbc_envs.robots.g1_data import default_joint_pos
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig, ablation
from zerowbc_envs.utils import jit_rotations as jr
from zerowbc_envs.utils.rotations import quat_to_matrix

MANIFEST_FORMAT = "zerowbc.policy-manifest"
MANIFEST_VERSION = 2
OBS_NAME = "policy"
ACTION_NAME = "action"
AXES = ("x", "y", "z")
# The body of the floating base: the kernel reads heading and anchor from its free joint (root_qpos).
ANCHOR_BODY = g1.ROOT_BODY
# The heading (yaw-only) frame of a quaternion, as jit_rotations.yaw_of computes it.
YAW_FORMULA = "yaw = atan2(2 (w z + x y), 1 - 2 (y^2 + z^2)) of the anchor's world quaternion (w, x, y, z)"


def rotation_6d_elements() -> list[list[int]]:
    """[row, column] of the rotation matrix behind each of the 6 values, read off the kernel's own
    ``to_6d`` on a generic rotation (all nine entries distinct), so the manifest follows the code."""
    q = np.array([0.8, 0.1, -0.3, 0.5])
    q /= np.linalg.norm(q)
    matrix = quat_to_matrix(q)
    six = np.empty(6)
    jr.to_6d(q, six)
    elements = []
    for value in six:
        rows, cols = np.nonzero(np.isclose(matrix, value, rtol=0.0, atol=1e-12))
        if len(rows) != 1:
            raise AssertionError(f"6-D value {value} is not one entry of {matrix}")
        elements.append([int(rows[0]), int(cols[0])])
    return elements


def conventions() -> dict[str, Any]:
    elements = rotation_6d_elements()
    columns = sorted({c for _, c in elements})
    return {
        "units": "SI: m, rad, s (velocities m/s and rad/s)",
        "world_frame": "z up, gravity along -z",
        "quaternion": "w, x, y, z (MuJoCo order), Hamilton product, unit length",
        "anchor_body": ANCHOR_BODY,
        "anchor_state": ("position and orientation of the anchor body in the world: the robot's floating base "
                         "(MuJoCo free joint qpos[0:3] and qpos[3:7], equal to data.xpos and data.xquat of the body)"),
        "rotation_6d": {
            "elements": elements,  # [row, column] of R per value
            "columns": columns,
            "description": (f"entries of the 3x3 rotation matrix R (columns {columns}) in this order: "
                            + ", ".join(f"R[{r}][{c}]" for r, c in elements)),
        },
        "heading_frame": {
            "body": ANCHOR_BODY,
            "yaw": YAW_FORMULA,
            "definition": ("yaw-only frame of the robot's current anchor: origin at the anchor's world position, "
                           "axes rotated by yaw about world z (no roll or pitch)"),
            "vector": "v_heading = Rz(-yaw) v_world",
            "position": ("p_heading = Rz(-yaw) (p_world - anchor_position_world); "
                         "its z is relative to the anchor's height"),
            "orientation": "q_heading = qz(-yaw) * q_world, qz(a) = (cos(a/2), 0, 0, sin(a/2))",
        },
    }


def g_inter_section() -> dict[str, Any]:
    """The 33 interaction-target values of one target: inner order, bodies, frame."""
    keys, bodies = g1.INTERACTION_KEYS, g1.INTERACTION_BODIES
    elements = [""] * G_INTER_LAYOUT["root_ang_vel"].stop
    for quantity in ("pos", "lin_vel"):
        start = G_INTER_LAYOUT[quantity].start
        for k, key in enumerate(keys):
            for a, axis in enumerate(AXES):
                elements[start + 3 * k + a] = f"{quantity}.{key}.{axis}"
    for a, axis in enumerate(AXES):
        elements[G_INTER_LAYOUT["root_ang_vel"].start + a] = f"root_ang_vel.{axis}"
    return {
        "source": "the reference clip's g_inter (MotionClip.g_inter, world frame), same 33-value order",
        "layout": {name: [s.start, s.stop] for name, s in G_INTER_LAYOUT.items()},
        "bodies": [{"key": key, "body": body} for key, body in zip(keys, bodies)],
        "elements": elements,
        "frame": "heading",
        "transform": {
            "pos": "position: Rz(-yaw) (p_ref_world - anchor_position_world), per body",
            "lin_vel": "vector: Rz(-yaw) v_ref_world, per body",
            "root_ang_vel": "vector: Rz(-yaw) w_ref_world",
        },
    }


def command_section(config: TrackingEnvConfig, layout: dict[str, list[int]], target_dim: int) -> dict[str, Any]:
    """The target slots of the command: which reference frame each holds and whether the variant zeroes it."""
    command = config.command
    groups = (("current_target", command.current, not command.include_current),
              ("short_future_targets", command.short_horizon, False),
              ("long_future_targets", command.long_horizon, not command.include_long_horizon))
    slots = []
    for group, offsets, zeroed in groups:
        start = layout[group][0]
        for k, offset in enumerate(offsets):
            slots.append({"group": group, "offset": int(offset), "start": start + k * target_dim,
                          "stop": start + (k + 1) * target_dim, "zeroed": bool(zeroed)})
    return {
        "slots": slots,
        "offsets": [int(k) for k in command.offsets],
        "offset_unit": f"control steps of the reference at {1.0 / config.control_dt:g} Hz",
        "reference_frame": ("slot frame = min(current_frame + offset, last_frame): past the clip's end the last "
                            "frame repeats; current_frame advances by one per control step"),
        "g_inter_zeroed": not command.include_interaction,
        "zeroed": "a zeroed slot (or g_inter when g_inter_zeroed) is all zeros: the variant was trained so",
    }


def target_terms() -> dict[str, Any]:
    return {
        "joint_pos_ref": "reference joint angles in joint_order, absolute (not relative to the default pose), rad",
        "joint_vel_ref": "reference joint velocities in joint_order, rad/s",
        "g_inter": g_inter_section(),
        "root_height_ref": "the reference anchor's world z (absolute height above the floor), m",
        "root_ori_ref_6d": "the reference anchor orientation in the robot's heading frame, qz(-yaw) * q_ref, as 6-D",
    }


def proprioception_terms(config: TrackingEnvConfig) -> dict[str, Any]:
    clip = "+-control.action_bound per joint" if config.action_clip is None else f"+-{config.action_clip}"
    return {
        "motion_anchor_ori_b": ("reference anchor orientation of the current frame in the robot anchor's body frame: "
                                "conj(q_anchor) * q_ref_anchor (R_anchor^T R_ref), as 6-D"),
        "base_ang_vel": {"frame": "body", "body": ANCHOR_BODY,
                         "meaning": ("angular velocity of the anchor in its own link frame (not its inertial frame), "
                                     "what a gyro on the pelvis aligned with that frame reports (MuJoCo: free joint "
                                     "qvel[3:6], or mj_objectVelocity of mjOBJ_XBODY with flg_local=1)"),
                         "unit": "rad/s"},
        "joint_pos": {"relative_to": "default_joint_pos", "meaning": "q - default_joint_pos, joint_order, rad"},
        "joint_vel": {"meaning": "joint velocities, joint_order, rad/s"},
        "prev_actions": {"clipped": True, "clip": clip,
                         "meaning": ("the previous control step's action after clipping (what produced the current "
                                     "PD targets); zeros on the first step of an episode")},
    }


def normalizer_section(policy: CheckpointPolicy) -> dict[str, Any]:
    norm = policy.module.actor.norm
    floor = float(norm.std_floor)
    std = np.sqrt(norm.var.numpy() + floor**2)
    return {
        "in_graph": True,
        "formula": "clip((x - mean) / std, -clip, clip) with std = sqrt(var + std_floor^2), inside the ONNX graph",
        "feed": "the raw observation: do not normalize it again",
        "std_floor": floor,
        "clip": float(norm.clip),
        "mean": norm.mean.numpy().tolist(),
        "std": std.tolist(),
    }


def control_section(config: TrackingEnvConfig) -> dict[str, Any]:
    gains = g1.actuator_gains()
    defaults = default_joint_pos()
    limits = np.array([g1.JOINTS[name].range for name in g1.JOINT_NAMES])
    bound = (np.maximum(np.abs(limits[:, 0] - defaults), np.abs(limits[:, 1] - defaults)) / gains.action_scale
             if config.action_clip is None else np.full(len(g1.JOINT_NAMES), config.action_clip))
    return {
        "dt": config.control_dt, "physics_dt": config.physics_dt, "decimation": config.decimation,
        "pd_target": "q* = default_joint_pos + action_scale * clip(action, -action_bound, action_bound)",
        "kp": gains.kp.tolist(), "kd": gains.kd.tolist(), "effort_limit": gains.effort.tolist(),
        "default_joint_pos": defaults.tolist(), "action_scale": gains.action_scale.tolist(),
        "action_bound": bound.tolist(),
    }


def build_manifest(policy: CheckpointPolicy) -> dict[str, Any]:
    """The manifest of ``policy`` (everything but the ONNX file's hash, see :mod:`agents.export`)."""
    config = ablation(policy.variant, TrackingEnvConfig())
    structure = policy.structure
    layout = {k: [s.start, s.stop] for k, s in structure["policy"].items()}
    target_layout = {k: [s.start, s.stop] for k, s in structure["target"].items()}
    target_dim = max(stop for _, stop in target_layout.values())
    return {
        "format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "variant": policy.variant,
        "iteration": policy.iteration,
        "conventions": conventions(),
        "robot": {"joint_order": list(g1.JOINT_NAMES), "default_joint_pos": default_joint_pos().tolist(),
                  "anchor_body": ANCHOR_BODY,
                  "interaction_bodies": dict(zip(g1.INTERACTION_KEYS, g1.INTERACTION_BODIES))},
        "input": {"name": OBS_NAME, "dim": layout["prev_actions"][1], "dtype": "float32", "layout": layout,
                  "target_layout": target_layout, "command": command_section(config, layout, target_dim),
                  "target_terms": target_terms(), "proprioception": proprioception_terms(config),
                  "normalizer": normalizer_section(policy)},
        "output": {"name": ACTION_NAME, "dim": len(g1.JOINT_NAMES), "joint_order": list(g1.JOINT_NAMES),
                   "clipped_in_graph": False,
                   "meaning": "q_target = default_joint_pos + action_scale * clip(action, -bound, bound)"},
        "control": control_section(config),
    }
