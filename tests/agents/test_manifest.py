"""The export manifest leaves nothing to guess: the 880-d observation is rebuilt from it alone.

The rebuild below uses only the manifest JSON, plain MuJoCo state (qpos, qvel, xpos, xquat, body
velocities) and the reference clip's arrays, with its own numpy quaternion math: no project code
computes any part of it. It must match the environment's observation to 1e-5.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import torch
from support.tracking import turning_clip

from agents.export import HASH_FIELD, METADATA_KEY, export, read_metadata
from agents.manifest import build_manifest
from agents.policies import CheckpointPolicy
from agents.torchrl.models import ModelConfig
from agents.torchrl.train import CHECKPOINT_NAME, TrainConfig, Trainer
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig, ablation
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv

TINY = dict(num_envs=2, steps_per_env=8, minibatches=2, epochs=1, iterations=1,
            model=ModelConfig(actor_hidden=(16,), critic_hidden=(16,), encoder_channels=4, encoder_out=4))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A saved (untrained) checkpoint with a non-trivial observation normalizer, exported."""
    pytest.importorskip("onnx")
    out = tmp_path_factory.mktemp("run")
    trainer = Trainer(TrainConfig(**TINY, out_dir=str(out)))
    norm = trainer.actor_net.norm
    generator = torch.Generator().manual_seed(0)
    norm.mean.copy_(torch.randn(norm.mean.shape, generator=generator, dtype=torch.float64))
    norm.var.copy_(torch.rand(norm.var.shape, generator=generator, dtype=torch.float64) * 4)
    trainer.save()
    trainer.close()
    onnx_path, json_path = export(out / CHECKPOINT_NAME, out / "export")
    return out / CHECKPOINT_NAME, onnx_path, json.loads(json_path.read_text())


@pytest.fixture(scope="module")
def clip():
    return turning_clip()


# ---------------------------------------------------------------- a deployment's own math (numpy only)
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def six_d(manifest: dict, q: np.ndarray) -> np.ndarray:
    m = quat_matrix(q)
    return np.array([m[r, c] for r, c in manifest["conventions"]["rotation_6d"]["elements"]])


def yaw_of(q: np.ndarray) -> float:  # the manifest's heading_frame.yaw formula
    w, x, y, z = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def slices(layout: dict[str, list[int]]) -> dict[str, slice]:
    return {name: slice(*bounds) for name, bounds in layout.items()}


def rebuild_target(manifest: dict, clip, row: int, anchor_pos: np.ndarray, anchor_quat: np.ndarray) -> np.ndarray:
    terms = slices(manifest["input"]["target_layout"])
    out = np.zeros(max(s.stop for s in terms.values()))
    out[terms["joint_pos_ref"]] = clip.joint_pos[row]
    out[terms["joint_vel_ref"]] = clip.joint_vel[row]
    yaw = yaw_of(anchor_quat)
    if not manifest["input"]["command"]["g_inter_zeroed"]:
        g_inter = manifest["input"]["target_terms"]["g_inter"]
        world = clip.g_inter[row]
        values = np.empty(len(g_inter["elements"]))
        for group, (start, stop) in g_inter["layout"].items():
            vectors = world[start:stop].reshape(-1, 3)
            if group == "pos":  # positions are relative to the anchor, then rotated (transform.pos)
                vectors = vectors - anchor_pos
            values[start:stop] = (rz(-yaw) @ vectors.T).T.reshape(-1)
        out[terms["g_inter"]] = values
    out[terms["root_height_ref"]] = clip.root_pos[row, 2]
    heading = np.array([np.cos(-yaw / 2), 0.0, 0.0, np.sin(-yaw / 2)])
    out[terms["root_ori_ref_6d"]] = six_d(manifest, quat_mul(heading, clip.root_quat[row]))
    return out


def rebuild_observation(manifest: dict, model: mujoco.MjModel, data: mujoco.MjData, clip, frame: int,
                        prev_action: np.ndarray) -> np.ndarray:
    layout = slices(manifest["input"]["layout"])
    obs = np.zeros(manifest["input"]["dim"])
    anchor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, manifest["conventions"]["anchor_body"])
    anchor_pos, anchor_quat = data.xpos[anchor].copy(), data.xquat[anchor].copy()
    last = clip.num_frames - 1
    for slot in manifest["input"]["command"]["slots"]:
        if not slot["zeroed"]:
            row = min(frame + slot["offset"], last)
            obs[slot["start"]:slot["stop"]] = rebuild_target(manifest, clip, row, anchor_pos, anchor_quat)
    obs[layout["motion_anchor_ori_b"]] = six_d(manifest, quat_mul(quat_conj(anchor_quat), clip.root_quat[frame]))
    proprio = manifest["input"]["proprioception"]
    velocity = np.zeros(6)
    # The anchor's link frame (mjOBJ_XBODY; mjOBJ_BODY would be its inertial frame); local: in that frame.
    local = {"body": 1, "world": 0}[proprio["base_ang_vel"]["frame"]]
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, anchor, velocity, local)
    obs[layout["base_ang_vel"]] = velocity[:3]
    joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in manifest["robot"]["joint_order"]]
    q = data.qpos[model.jnt_qposadr[joints]]
    assert proprio["joint_pos"]["relative_to"] == "default_joint_pos"
    obs[layout["joint_pos"]] = q - np.array(manifest["robot"]["default_joint_pos"])
    obs[layout["joint_vel"]] = data.qvel[model.jnt_dofadr[joints]]
    bound = np.array(manifest["control"]["action_bound"])
    clipped = proprio["prev_actions"]["clipped"]
    obs[layout["prev_actions"]] = np.clip(prev_action, -bound, bound) if clipped else prev_action
    return obs


# ---------------------------------------------------------------- tests
@pytest.mark.parametrize("variant, start, steps", [("ours", 30, 5), ("ours", 100, 4), ("wo_interact", 40, 3),
                                                   ("wo_curr", 20, 2)])
def test_observation_rebuilt_from_the_manifest_alone(exported, clip, variant, start, steps):
    checkpoint, _, manifest = exported
    if variant != "ours":  # the same policy as if trained as the variant: only the manifest's slots change
        policy = CheckpointPolicy(checkpoint)
        policy.variant = variant
        manifest = json.loads(json.dumps(build_manifest(policy)))
    env = G1InteractiveTrackingEnv(ablation(variant, TrackingEnvConfig()), motions=[clip])  # reset noise on
    rng = np.random.default_rng(start)
    obs, _ = env.reset(seed=start, options={"clip": 0, "start_frame": start})
    action = np.zeros(29)
    np.testing.assert_allclose(obs["policy"], rebuild_observation(manifest, env.model, env.data, clip, start, action),
                               atol=1e-5)
    bound = np.array(manifest["control"]["action_bound"])
    np.testing.assert_allclose(bound, env.action_space.high, rtol=1e-6)
    for step in range(1, steps + 1):
        action = env.reference_action() + rng.normal(scale=0.3, size=29)
        action[3] = 2.5 * bound[3] * (-1) ** step  # beyond the bound: the observation reports it clipped
        obs, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        frame = start + step  # the runtime's own clock: one reference frame per control step
        assert info["frame"] == frame
        rebuilt = rebuild_observation(manifest, env.model, env.data, clip, frame, action)
        np.testing.assert_allclose(obs["policy"], rebuilt, atol=1e-5)
    env.close()


def test_g_inter_elements_name_the_bodies_in_their_order(exported, clip):
    """With robot-derived targets, each named position is that body's position in the reference pose."""
    _, _, manifest = exported
    g_inter = manifest["input"]["target_terms"]["g_inter"]
    bodies = {b["key"]: b["body"] for b in g_inter["bodies"]}
    env = G1InteractiveTrackingEnv(motions=[clip])
    model, data = env.model, mujoco.MjData(env.model)
    joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in manifest["robot"]["joint_order"]]
    frame = 50
    anchor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, manifest["conventions"]["anchor_body"])
    root = model.jnt_qposadr[model.body_jntadr[anchor]]  # the anchor's free joint: position, then quaternion
    data.qpos[root:root + 7] = np.concatenate((clip.root_pos[frame], clip.root_quat[frame]))
    data.qpos[model.jnt_qposadr[joints]] = clip.joint_pos[frame]
    mujoco.mj_kinematics(model, data)
    for i, element in enumerate(g_inter["elements"]):
        quantity, *rest = element.split(".")
        if quantity == "pos":
            key, axis = rest
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, bodies[key])
            assert clip.g_inter[frame, i] == pytest.approx(data.xpos[body, "xyz".index(axis)], abs=1e-6), element
    assert g_inter["elements"][-3:] == ["root_ang_vel.x", "root_ang_vel.y", "root_ang_vel.z"]
    env.close()


def test_onnx_metadata_is_the_manifest(exported):
    onnx = pytest.importorskip("onnx")
    import hashlib

    _, onnx_path, manifest = exported
    embedded = read_metadata(onnx_path)
    assert embedded == {k: v for k, v in manifest.items() if k != HASH_FIELD}
    assert manifest[HASH_FIELD] == hashlib.sha256(onnx_path.read_bytes()).hexdigest()
    keys = [p.key for p in onnx.load(str(onnx_path)).metadata_props]
    assert keys.count(METADATA_KEY) == 1


def test_manifest_states_the_conventions(exported):
    checkpoint, _, manifest = exported
    assert manifest["conventions"]["anchor_body"] == "pelvis"
    assert manifest["conventions"]["rotation_6d"]["elements"] == [[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]]
    assert manifest["input"]["proprioception"]["base_ang_vel"]["frame"] == "body"
    assert manifest["input"]["proprioception"]["prev_actions"]["clipped"] is True
    assert [s["offset"] for s in manifest["input"]["command"]["slots"]] == [0, 1, 2, 5, 10, 15, 20, 25]
    assert manifest["input"]["layout"]["long_future_targets"] == [294, 784]


def test_manifest_normalizer_is_the_graphs(exported):
    checkpoint, _, manifest = exported
    norm = manifest["input"]["normalizer"]
    assert norm["in_graph"] is True
    x = np.random.default_rng(1).normal(scale=3.0, size=(8, manifest["input"]["dim"]))
    mean, std = np.array(norm["mean"]), np.array(norm["std"])
    expected = np.clip((x - mean) / std, -norm["clip"], norm["clip"])
    module = CheckpointPolicy(checkpoint).module.actor.norm
    with torch.no_grad():
        actual = module(torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(actual, expected, atol=1e-9)
    assert not np.allclose(mean, 0.0) and norm["std_floor"] > 0
