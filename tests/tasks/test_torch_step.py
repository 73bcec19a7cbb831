"""The step kernel and the declared terms on torch (``torch.vmap`` over the numba source) against the numba kernel.

Both compute in float64 from the same source, so the outputs are expected equal to rounding: the
tolerances are 1e-12 (float64 values) and 1e-6 (float32 observations); measured: at most 2.2e-16.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from support.scenes import seated_pose, sofa, still_clip
from support.tracking import standing_clip, turning_clip

from zerowbc_envs.robots import g1
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.tasks.tracking import kernel, torch_step, torch_terms
from zerowbc_envs.tasks.tracking import rewards as rew
from zerowbc_envs.tasks.tracking import terminations as term
from zerowbc_envs.tasks.tracking.config import TerminationConfig, TrackingEnvConfig, ablation
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.tasks.tracking.term_inputs import TermInputs
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

N_J = len(g1.JOINT_NAMES)


def _random_inputs(rng: np.random.Generator, batch: int) -> tuple[dict, dict]:
    def quats(*shape):
        q = rng.standard_normal((*shape, 4))
        return q / np.linalg.norm(q, axis=-1, keepdims=True)

    n_b = rew.N_BODIES
    ref = 0.3 * rng.standard_normal((batch, max(s.stop for s in REF_COLUMNS.values())))
    start = REF_COLUMNS["body_quat_w"].start
    ref[:, start:start + 4 * n_b] = quats(batch, n_b).reshape(batch, -1)
    batched = dict(
        body_pos=rng.standard_normal((batch, n_b, 3)), body_quat=quats(batch, n_b),
        body_vel=rng.standard_normal((batch, n_b, 3)), body_ang_vel=rng.standard_normal((batch, n_b, 3)),
        root_ang_vel_w=rng.standard_normal((batch, 3)), joint_pos=1.2 * rng.standard_normal((batch, N_J)),
        joint_vel=rng.standard_normal((batch, N_J)), ref=ref, body_pos_b=rng.standard_normal((batch, 3 * n_b)),
        body_ori_b=rng.standard_normal((batch, 6 * n_b)), ref_pos_b=rng.standard_normal((batch, 3 * n_b)),
        ref_ori_b=rng.standard_normal((batch, 6 * n_b)), action=rng.standard_normal((batch, N_J)),
        prev_action=rng.standard_normal((batch, N_J)), contact_force=30.0 * rng.standard_normal((batch, 6, 3)),
        scratch=np.zeros((batch, 16)))
    shared = dict(soft_limits=np.stack([-np.ones(N_J), np.ones(N_J)], axis=1), undesired=np.array([0, 2, 3]),
                  contact_threshold=20.0)
    return batched, shared


def test_every_declared_term_and_failure_gives_the_numba_value_on_torch():
    rng = np.random.default_rng(0)
    batched, shared = _random_inputs(rng, 16)
    n = len(rew.KERNEL_TERMS)
    enabled = np.ones(n)
    enabled[rew.KERNEL_TERMS.index("body_ori")] = 0.0  # a disabled term is 0 on both paths
    sigmas = rng.uniform(0.5, 2.0, n)
    thresholds = np.array([0.5, 0.5, 1.0])
    expected_terms, expected_failures = np.zeros((16, n)), np.zeros((16, term.KERNEL_FAILURES))
    for b in range(16):
        x = TermInputs(**{k: v[b] for k, v in batched.items()}, **shared)
        rew.evaluate_terms(x, enabled, sigmas, expected_terms[b])
        term.evaluate_failures(x, thresholds, expected_failures[b])
    x = TermInputs(**{k: torch.from_numpy(v) for k, v in batched.items()}, **shared)
    np.testing.assert_allclose(torch_terms.reward_terms(x, enabled, sigmas).numpy(), expected_terms, rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(torch_terms.failures(x, thresholds).numpy(), expected_failures.astype(bool))
    # The inputs reach both sides of every count and threshold (no vacuous comparison).
    for name in ("joint_limit", "undesired_contacts"):
        column = expected_terms[:, rew.KERNEL_TERMS.index(name)]
        assert 0 < column.min() < column.max()
    assert 0 < expected_failures.mean() < 1


def _sofa_clip():
    pose = seated_pose()
    return still_clip(pose, (0.0, 0.0, 0.75), "sofa", SceneSpec((sofa(-0.17),)), frames=40)


CASES = {
    "training": (TrackingEnvConfig.for_training(), None),
    "general_terms": (ablation("general", TrackingEnvConfig.for_training()), None),
    "wo_curr": (ablation("wo_curr"), None),
    "wo_fc": (ablation("wo_fc"), None),
    "no_terminations": (dataclasses.replace(TrackingEnvConfig(), terminations=TerminationConfig(enabled=False)), None),
    "sofa_scene": (TrackingEnvConfig(episode_length_s=1.0), "sofa"),
    # Clips that end and an episode limit that passes within the rollout: truncations beside failures.
    "short_clips": (TrackingEnvConfig(episode_length_s=0.3), "short"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_torch_step_equals_the_kernel_over_a_rollout(case):
    """Observations, reward terms, rewards, every flag and the metrics, at steps of a rollout whose random
    actions make envs fail and fall on (the core steps without resets; in the sofa scene the robot also
    presses on a prop whose contact is allowed)."""
    config, scene = CASES[case]
    motions = {"sofa": [_sofa_clip(), standing_clip()], "short": [standing_clip(frames=12), turning_clip(frames=30)],
               None: [turning_clip(), standing_clip()]}[scene]
    env = G1InteractiveTrackingVectorEnv(4, config=config, motions=motions)
    env.reset(seed=2)
    core = env.core
    rng = np.random.default_rng(1)
    fired = np.zeros(len(kernel.FLAG_NAMES))
    for step in range(36):  # envs start failing after about 0.45 s
        core.step(env.reference_action() + 2.0 * rng.standard_normal((4, N_J)))
        if step % 6 != 5:
            continue
        obs, out, args = core._kernel_buffers(np.zeros(4, dtype=bool))
        out.fill(0.0)  # the physics flag's column is the host's to write (after the kernel), as on torch
        kernel.evaluate_batch(*args)
        t_obs, t_out = torch_step.evaluate(*torch_step.core_inputs(core))
        assert t_obs.dtype == torch.float32 and t_out.dtype == torch.float64
        np.testing.assert_allclose(t_obs.numpy(), obs, rtol=0, atol=1e-6)
        np.testing.assert_allclose(t_out.numpy(), out, rtol=0, atol=1e-12)
        fired += out[:, core.output_layout["flags"]].sum(axis=0)
    if config.terminations.enabled:
        assert fired[kernel.F_TERMINATED] > 0  # failures were compared while they fired
    if scene == "short":  # and time-outs of both kinds, truncating episodes that had not failed
        assert fired[kernel.F_CLIP_END] > 0 and fired[kernel.F_TIME_LIMIT] > 0 and fired[kernel.F_TRUNCATED] > 0
    env.close()


def test_on_the_warp_backend_the_state_evaluates_where_it_was_stepped():
    """The warp backend's device rows (float32) evaluated on torch match the kernel on its host buffer,
    within float32 rounding: no host copy is needed for the observations and rewards."""
    pytest.importorskip("mujoco_warp")
    env = G1InteractiveTrackingVectorEnv(3, config=TrackingEnvConfig(backend="warp"),
                                         motions=[turning_clip(), standing_clip()])
    env.reset(seed=4)
    core = env.core
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(env.reference_action() + 0.1 * rng.standard_normal((3, N_J)))
    obs, out, args = core._kernel_buffers(np.zeros(3, dtype=bool))
    out.fill(0.0)
    kernel.evaluate_batch(*args)
    state = core.physics.device_state()
    t_obs, t_out = torch_step.evaluate(*torch_step.core_inputs(core, state.device, state=state))
    layout = core.output_layout
    contact = core.critic_layout["foot_contact_forces"]
    critic = t_obs[:, layout["critic"]].cpu().numpy()
    np.testing.assert_allclose(t_obs[:, layout["policy"]].cpu().numpy(), obs[:, layout["policy"]], atol=1e-4)
    np.testing.assert_allclose(np.delete(critic, np.r_[contact], axis=1),
                               np.delete(obs[:, layout["critic"]], np.r_[contact], axis=1), atol=1e-4)
    np.testing.assert_allclose(t_out[:, layout["reward"]].cpu().numpy(), out[:, layout["reward"]], atol=1e-5)
    np.testing.assert_array_equal(t_out[:, layout["flags"]].cpu().numpy(), out[:, layout["flags"]])
    env.close()


def test_the_action_step_on_torch_equals_the_kernels_and_leaves_inactive_rows():
    env = G1InteractiveTrackingVectorEnv(5, config=TrackingEnvConfig(), motions=[standing_clip(frames=12),
                                                                                turning_clip()])
    env.reset(seed=0)
    core = env.core
    rng = np.random.default_rng(3)
    for _ in range(14):  # past the 12-frame clip's end: its frame no longer advances
        core.step(env.reference_action() + 0.3 * rng.standard_normal((5, N_J)))
    action = 3.0 * rng.standard_normal((5, N_J))  # beyond the bounds in places
    active = np.array([True, False, True, True, False])
    host = [a.copy() for a in (core.cursor, core.action, core.prev_action, core.ctrl)]
    device = [torch.from_numpy(a.copy()) for a in host]
    consts = (core.action_bound, core.default_joint_pos, core.action_scale, core._actuator_cols)
    assert kernel.prepare_step(action, *consts, active, *host) == -1
    torch_step.apply_actions(torch.from_numpy(action), *consts, *device, active=torch.from_numpy(active))
    for expected, got in zip(host, device):
        np.testing.assert_array_equal(got.numpy(), expected)
    before = (core.cursor, core.action, core.prev_action, core.ctrl)
    for was, now in zip(before, host):  # inactive rows kept, active ones changed
        np.testing.assert_array_equal(now[~active], was[~active])
    assert (np.abs(action) > core.action_bound).any() and (host[1][active] == core.action_bound).any()
    ends = host[0][:, 0] + host[0][:, 2] >= host[0][:, 1]
    assert ends.any() and (~ends).any()  # both sides of the frame's advance were compared
    action[2, 5] = np.nan
    with pytest.raises(ValueError, match=r"\[\[2, 5\]\]"):
        torch_step.apply_actions(torch.from_numpy(action), *consts, *device)
    np.testing.assert_array_equal(device[1].numpy(), host[1])  # nothing written
    env.close()
