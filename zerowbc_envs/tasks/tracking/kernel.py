"""The per-step evaluation kernel: observations, reward terms, failures and metrics for a batch.

One compiled call per control step replaces a few hundred small numpy calls, so that a
single environment costs little more than its physics. The kernel only composes the term
functions of :mod:`observations`, :mod:`rewards` and :mod:`terminations`.
"""

from __future__ import annotations

import os
from collections import namedtuple
from dataclasses import dataclass

import numba
import numpy as np

from zerowbc_envs.robots.g1 import G1Indices
from zerowbc_envs.tasks.tracking import observations as obs
from zerowbc_envs.tasks.tracking import rewards as rew
from zerowbc_envs.tasks.tracking import terminations as term
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.tasks.tracking.term_inputs import TermInputs
from zerowbc_envs.utils import jit_rotations as jr

# numba's OpenMP layer keeps its threads spinning after a parallel region, which steals the cores
# from the physics thread pool that runs next (measured: physics 1.6x slower); its own workqueue
# layer sleeps instead. An explicit NUMBA_THREADING_LAYER still wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

METRIC_COLUMNS: tuple[str, ...] = ("mpjpe", "mpjae", "mpjve", "mpipe", "mpive")
M_MPJPE, M_MPJAE, M_MPJVE, M_MPIPE, M_MPIVE = (METRIC_COLUMNS.index(name) for name in
                                               ("mpjpe", "mpjae", "mpjve", "mpipe", "mpive"))
N_TERMS = len(rew.KERNEL_TERMS)
_R_IP = REF_COLUMNS["inter_pos_w"].start
_R_IV = REF_COLUMNS["inter_vel_w"].start
_R_JP = REF_COLUMNS["joint_pos"].start
_R_JV = REF_COLUMNS["joint_vel"].start
_R_BP = REF_COLUMNS["body_pos_w"].start
REF_COLUMNS_ROOT_QUAT = REF_COLUMNS["root_quat"].start
N_J = obs.N_JOINTS
N_B = obs.N_BODIES
# The critic's extra columns, by name (observations.CRITIC_EXTRA_LAYOUT). The four anchor-relative
# blocks are computed once in float64 (``anchor_rel``, which the general reward terms read) in the
# layout's order, then copied into the critic row.
_X = obs.CRITIC_EXTRA_LAYOUT
_X_LIN, _X_HEIGHT, _X_FEET, _X_PARAMS = (_X[n].start for n in ("base_lin_vel", "root_height", "foot_contact_forces",
                                                                "physics_params"))
_X_ANCHOR = _X["body_pos_b"].start
_A_POS, _A_ORI, _A_REF_POS, _A_REF_ORI = ((_X[n].start - _X_ANCHOR, _X[n].stop - _X_ANCHOR)
                                          for n in ("body_pos_b", "body_ori_b", "body_pos_ref_b", "body_ori_ref_b"))
N_ANCHOR_REL = _A_REF_ORI[1]


@dataclass(frozen=True)
class StateIndex:
    """Index arrays into one row of the physics state buffer [qpos | qvel | sensordata]."""

    root_qpos: np.ndarray
    root_qvel: np.ndarray
    joint_qpos: np.ndarray
    joint_qvel: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    body_linvel: np.ndarray
    body_angvel: np.ndarray
    contact_force: np.ndarray

    @classmethod
    def from_indices(cls, indices: G1Indices, nq: int, nv: int) -> StateIndex:
        s = nq + nv
        return cls(indices.root_qpos, indices.root_qvel + nq, indices.joint_qpos, indices.joint_qvel + nq,
                   indices.body_pos + s, indices.body_quat + s, indices.body_linvel + s, indices.body_angvel + s,
                   indices.contact_force + s)


@jr.jit
def _gather(row: np.ndarray, index: np.ndarray, out: np.ndarray) -> None:
    flat_index = index.reshape(-1)
    flat_out = out.reshape(-1)
    for i in range(flat_index.shape[0]):
        flat_out[i] = row[flat_index[i]]


@jr.jit
def _metrics(body_pos, joint_pos, joint_vel, body_vel, ref, inter, out) -> None:
    e = 0.0
    for n in range(N_B):
        e += np.sqrt((body_pos[n, 0] - ref[_R_BP + 3 * n]) ** 2 + (body_pos[n, 1] - ref[_R_BP + 3 * n + 1]) ** 2
                     + (body_pos[n, 2] - ref[_R_BP + 3 * n + 2]) ** 2)
    out[M_MPJPE] = e / N_B
    ea = 0.0
    ev = 0.0
    for j in range(N_J):
        ea += abs(joint_pos[j] - ref[_R_JP + j])
        ev += abs(joint_vel[j] - ref[_R_JV + j])
    out[M_MPJAE] = ea / N_J
    out[M_MPJVE] = ev / N_J
    ep = 0.0
    eq = 0.0
    for k in range(inter.shape[0]):
        ep += np.sqrt(rew.sq_dist(body_pos[inter[k]], ref, _R_IP + 3 * k))
        eq += np.sqrt(rew.sq_dist(body_vel[inter[k]], ref, _R_IV + 3 * k))
    out[M_MPIPE] = ep / inter.shape[0]
    out[M_MPIVE] = eq / inter.shape[0]


# ---------------------------------------------------------------- packed constants
# Integer header of the packed constants (positions in ``iconst``).
H_N_CONTACT, H_N_UNDESIRED, H_N_CURRENT, H_N_SHORT, H_INC_CURRENT, H_INC_LONG, H_INC_INTER, H_TERMINATE, \
    H_MAX_STEPS, H_CLIP_NEGATIVE, H_N_PROP_CONTACT = range(11)
N_HEADER = 11
# Output columns after policy and critic: terms, metrics, reward, then flags as 0/1.
FLAG_NAMES: tuple[str, ...] = ("terminated", "truncated", *term.TIME_OUT_NAMES, *term.FAILURE_NAMES)
F_TERMINATED, F_TRUNCATED, F_CLIP_END, F_TIME_LIMIT = (FLAG_NAMES.index(n) for n in ("terminated", "truncated",
                                                                                     "clip_end", "time_limit"))
F_FAILURES = FLAG_NAMES.index(term.KERNEL_FAILURE_NAMES[0])
N_FLAGS = len(FLAG_NAMES)


def pack_int_constants(index: StateIndex, undesired: np.ndarray, feet: np.ndarray, inter: np.ndarray,
                       n_current: int, n_short: int, include_current: bool, include_long: bool,
                       include_interaction: bool, terminations_enabled: bool, max_steps: int,
                       clip_negative: bool = False, prop_contacts: np.ndarray | None = None) -> np.ndarray:
    """``prop_contacts`` (P, 2): (contact-body row, state column) of each robot-prop force sensor whose
    force is part of the task and is taken out of that body's net force before the undesired-contacts test."""
    prop_contacts = np.zeros((0, 2), dtype=np.int64) if prop_contacts is None else prop_contacts
    header = [len(index.contact_force), len(undesired), n_current, n_short, include_current, include_long,
              include_interaction, terminations_enabled, max_steps, clip_negative, len(prop_contacts)]
    parts = [np.array(header), index.root_qpos, index.root_qvel, index.joint_qpos, index.joint_qvel,
             index.body_pos.reshape(-1), index.body_quat.reshape(-1), index.body_linvel.reshape(-1),
             index.body_angvel.reshape(-1), index.contact_force.reshape(-1), undesired, feet, inter,
             prop_contacts.reshape(-1)]
    return np.concatenate([np.asarray(p, dtype=np.int64).reshape(-1) for p in parts])


def pack_float_constants(default_joint_pos: np.ndarray, soft_limits: np.ndarray, sigmas: np.ndarray,
                         weights: np.ndarray, enabled: np.ndarray, thresholds: np.ndarray,
                         contact_threshold: float) -> np.ndarray:
    return np.concatenate((default_joint_pos, soft_limits.reshape(-1), sigmas, weights, enabled, thresholds,
                           [contact_threshold])).astype(np.float64)


def output_layout(policy_dim: int, critic_dim: int) -> dict[str, slice]:
    """Columns of the kernel's two outputs: observations (float32) and step values (float64)."""
    names = [("terms", N_TERMS), ("metrics", len(METRIC_COLUMNS)), ("reward", 1), ("flags", len(FLAG_NAMES))]
    out, start = {}, 0
    for name, size in names:
        out[name] = slice(start, start + size)
        start += size
    out["policy"] = slice(0, policy_dim)
    out["critic"] = slice(policy_dim, policy_dim + critic_dim)
    return out


@jr.jit
def prepare_step(action, bound, default_joint_pos, scale, actuator_cols, active, cursor, current, previous, ctrl):
    """Check and apply a (B, 29) action; returns -1, or the flat index of the first non-finite value.

    Nothing is modified when an entry is not finite. Otherwise, for each active environment: the
    action is clipped to +-bound and becomes ``current`` (the old one ``previous``), the PD targets
    default + scale * action are written to ``ctrl``, and the frame and episode step advance.
    """
    n_env, n_joint = action.shape
    for b in range(n_env):
        for j in range(n_joint):
            if not np.isfinite(action[b, j]):
                return b * n_joint + j
    for b in range(n_env):
        if active[b]:
            apply_action(action[b], bound, default_joint_pos, scale, actuator_cols, cursor[b], current[b], previous[b],
                         ctrl[b])
    return -1


@numba.njit(cache=True, nogil=True, inline="always")
def apply_action(action, bound, default_joint_pos, scale, actuator_cols, cursor, current, previous, ctrl) -> None:
    """One environment's (finite) action: clipped to +-bound it becomes ``current`` (the old one ``previous``),
    the PD targets default + scale * action go to ``ctrl``, and the frame (up to the clip's last row) and
    the episode step advance. Branch-free, so the torch path maps the same source over a batch."""
    for j in range(action.shape[0]):
        a = min(max(action[j], -bound[j]), bound[j])
        previous[j] = current[j]
        current[j] = a
        ctrl[actuator_cols[j]] = default_joint_pos[j] + scale[j] * a
    cursor[2] += cursor[0] + cursor[2] < cursor[1]
    cursor[3] += 1


# The packed constants, unpacked once per call (views into iconst/fconst); shared by every environment.
Constants = namedtuple("Constants", (
    "n_contact", "n_undesired", "n_current", "n_short", "include_current", "include_long", "include_interaction",
    "terminate", "max_steps", "clip_negative", "n_prop_contact", "i_root_qpos", "i_root_qvel", "i_joint_qpos",
    "i_joint_qvel", "i_body_pos", "i_body_quat", "i_body_linvel", "i_body_angvel", "i_contact", "undesired", "feet",
    "inter", "prop_contacts", "default_joint_pos", "soft_limits", "sigmas", "weights", "enabled", "thresholds",
    "contact_threshold",
))
# One environment's intermediate arrays: preallocated per thread on the C path, batched on torch.
Workspace = namedtuple("Workspace", (
    "root_qpos", "root_qvel", "joint_pos", "joint_vel", "body_pos", "body_quat", "body_vel", "body_ang", "contact",
    "contact_other", "ang_w", "lin_b", "anchor_rel", "scratch",
))
WORKSPACE_SHAPES = {"root_qpos": (7,), "root_qvel": (6,), "joint_pos": (N_J,), "joint_vel": (N_J,),
                    "body_pos": (N_B, 3), "body_quat": (N_B, 4), "body_vel": (N_B, 3), "body_ang": (N_B, 3),
                    "contact": ("n_contact", 3), "contact_other": ("n_contact", 3), "ang_w": (3,), "lin_b": (3,),
                    "anchor_rel": (N_ANCHOR_REL,), "scratch": (16,)}


@jr.jit
def unpack_constants(iconst, fconst) -> Constants:
    """The fields of :func:`pack_int_constants` / :func:`pack_float_constants`, by name."""
    n_contact, n_undesired = iconst[H_N_CONTACT], iconst[H_N_UNDESIRED]
    n_prop_contact = iconst[H_N_PROP_CONTACT]
    o = N_HEADER
    i_root_qpos = iconst[o:o + 7]
    o += 7
    i_root_qvel = iconst[o:o + 6]
    o += 6
    i_joint_qpos = iconst[o:o + N_J]
    o += N_J
    i_joint_qvel = iconst[o:o + N_J]
    o += N_J
    i_body_pos = iconst[o:o + 3 * N_B]
    o += 3 * N_B
    i_body_quat = iconst[o:o + 4 * N_B]
    o += 4 * N_B
    i_body_linvel = iconst[o:o + 3 * N_B]
    o += 3 * N_B
    i_body_angvel = iconst[o:o + 3 * N_B]
    o += 3 * N_B
    i_contact = iconst[o:o + 3 * n_contact]
    o += 3 * n_contact
    undesired = iconst[o:o + n_undesired]
    o += n_undesired
    feet = iconst[o:o + 2]
    o += 2
    inter = iconst[o:o + 5]
    o += 5
    prop_contacts = iconst[o:o + 2 * n_prop_contact].reshape(n_prop_contact, 2)
    f = 0
    default_joint_pos = fconst[f:f + N_J]
    f += N_J
    soft_limits = fconst[f:f + 2 * N_J].reshape(N_J, 2)
    f += 2 * N_J
    sigmas = fconst[f:f + N_TERMS]
    f += N_TERMS
    weights = fconst[f:f + N_TERMS]
    f += N_TERMS
    enabled = fconst[f:f + N_TERMS]
    f += N_TERMS
    thresholds = fconst[f:f + term.KERNEL_FAILURES]
    return Constants(n_contact, n_undesired, iconst[H_N_CURRENT], iconst[H_N_SHORT], iconst[H_INC_CURRENT] != 0,
                     iconst[H_INC_LONG] != 0, iconst[H_INC_INTER] != 0, iconst[H_TERMINATE] != 0,
                     iconst[H_MAX_STEPS], iconst[H_CLIP_NEGATIVE] != 0, n_prop_contact, i_root_qpos, i_root_qvel,
                     i_joint_qpos, i_joint_qvel, i_body_pos, i_body_quat, i_body_linvel, i_body_angvel, i_contact,
                     undesired, feet, inter, prop_contacts, default_joint_pos, soft_limits, sigmas, weights, enabled,
                     thresholds, fconst[f + term.KERNEL_FAILURES])


@jr.jit
def new_workspace(n_contact: int) -> Workspace:
    return Workspace(np.empty(7), np.empty(6), np.empty(N_J), np.empty(N_J), np.empty((N_B, 3)), np.empty((N_B, 4)),
                     np.empty((N_B, 3)), np.empty((N_B, 3)), np.empty((n_contact, 3)), np.empty((n_contact, 3)),
                     np.empty(3), np.empty(3), np.empty(N_ANCHOR_REL), np.empty(16))


@numba.njit(cache=True, nogil=True, inline="always")  # inlined into the loop: its tuples of arrays are not passed
def evaluate_env(s, table, cursor, offsets, action, prev_action, params, c: Constants, w: Workspace, obs_row, row):
    """Observations, reward terms, reward, termination flags and metrics of one environment.

    ``s`` is its state row, ``cursor`` its (first table row of the clip, last table row, frame, episode
    step); its reference rows are ``table[min(first + frame + offsets, last)]``: offset 0 first (the
    current frame, for rewards and failures), then the command frames. ``obs_row`` (policy | critic)
    and ``row`` (terms | metrics | reward | flags) are laid out by :func:`output_layout`. The same
    source runs batched on torch (:mod:`torch_step`): it branches on the constants only.
    """
    n_cmd = offsets.shape[0] - 1
    policy_dim = obs.PROPRIO_DIM + n_cmd * obs.TARGET_DIM
    critic_dim = policy_dim + obs.CRITIC_EXTRA_DIM
    c_terms = 0
    c_metrics = c_terms + N_TERMS
    c_reward = c_metrics + 5
    c_flags = c_reward + 1
    command_dim = n_cmd * obs.TARGET_DIM
    _gather(s, c.i_root_qpos, w.root_qpos)
    _gather(s, c.i_root_qvel, w.root_qvel)
    _gather(s, c.i_joint_qpos, w.joint_pos)
    _gather(s, c.i_joint_qvel, w.joint_vel)
    _gather(s, c.i_body_pos, w.body_pos)
    _gather(s, c.i_body_quat, w.body_quat)
    _gather(s, c.i_body_linvel, w.body_vel)
    _gather(s, c.i_body_angvel, w.body_ang)
    _gather(s, c.i_contact, w.contact)
    scratch = w.scratch
    root_qpos, root_qvel = w.root_qpos, w.root_qvel
    root_pos, root_quat = root_qpos[0:3], root_qpos[3:7]
    first, last, frame, step = cursor[0], cursor[1], cursor[2], cursor[3]
    ref = table[min(first + frame, last)]
    yaw = jr.yaw_of(root_quat)
    policy = obs_row[0:policy_dim]
    for k in range(n_cmd):
        target = policy[k * obs.TARGET_DIM:(k + 1) * obs.TARGET_DIM]
        zeroed = (k < c.n_current and not c.include_current) or (k >= c.n_current + c.n_short and not c.include_long)
        if zeroed:
            target[:] = 0.0
        else:
            obs.write_target(table[min(first + frame + offsets[1 + k], last)], root_pos, yaw,
                             c.include_interaction, target, scratch)
    obs.write_proprioception(root_quat, ref[REF_COLUMNS_ROOT_QUAT:REF_COLUMNS_ROOT_QUAT + 4], root_qvel[3:6],
                             w.joint_pos, c.default_joint_pos, w.joint_vel, action, policy[command_dim:], scratch)

    anchor_rel = w.anchor_rel
    a_pos = anchor_rel[_A_POS[0]:_A_POS[1]]
    a_ori = anchor_rel[_A_ORI[0]:_A_ORI[1]]
    a_ref_pos = anchor_rel[_A_REF_POS[0]:_A_REF_POS[1]]
    a_ref_ori = anchor_rel[_A_REF_ORI[0]:_A_REF_ORI[1]]
    obs.write_bodies_in_anchor(w.body_pos, w.body_quat, rew.ANCHOR, a_pos, a_ori, scratch)
    ref_pos, ref_quat = obs.reference_body_arrays(ref)
    obs.write_bodies_in_anchor(ref_pos, ref_quat, rew.ANCHOR, a_ref_pos, a_ref_ori, scratch)
    critic = obs_row[policy_dim:policy_dim + critic_dim]
    critic[:policy_dim] = policy
    extra = critic[policy_dim:]
    jr.rotate(root_quat, root_qvel[0:3], w.lin_b, True)
    extra[_X_LIN:_X_LIN + 3] = w.lin_b
    extra[_X_HEIGHT] = root_pos[2]
    extra[_X_ANCHOR:_X_ANCHOR + N_ANCHOR_REL] = anchor_rel
    for foot in range(2):
        extra[_X_FEET + 3 * foot:_X_FEET + 3 * foot + 3] = w.contact[c.feet[foot]]
    extra[_X_PARAMS:_X_PARAMS + params.shape[0]] = params

    jr.rotate(root_quat, root_qvel[3:6], w.ang_w, False)
    if c.n_prop_contact > 0:
        rew.remove_prop_contacts(w.contact, s, c.prop_contacts, w.contact_other)
    else:
        w.contact_other[:] = w.contact
    inputs = TermInputs(w.body_pos, w.body_quat, w.body_vel, w.body_ang, w.ang_w, w.joint_pos, w.joint_vel, ref,
                        a_pos, a_ori, a_ref_pos, a_ref_ori, action, prev_action, c.soft_limits,
                        w.contact_other, c.undesired, c.contact_threshold, scratch)
    terms = row[c_terms:c_terms + N_TERMS]
    rew.evaluate_terms(inputs, c.enabled, c.sigmas, terms)
    reward = 0.0
    for t in range(N_TERMS):
        reward += c.weights[t] * terms[t]
    row[c_reward] = max(reward, 0.0) if c.clip_negative else reward

    flags = row[c_flags:c_flags + N_FLAGS]
    failures = flags[F_FAILURES:F_FAILURES + term.KERNEL_FAILURES]
    if c.terminate:
        terminated = term.evaluate_failures(inputs, c.thresholds, failures)
    else:
        terminated = False
        failures[:] = 0.0
    clip_end = first + frame >= last
    time_limit = step >= c.max_steps
    flags[F_TERMINATED] = terminated
    flags[F_TRUNCATED] = (clip_end | time_limit) & (terminated ^ True)  # no `or`/`not`: the torch path maps this
    flags[F_CLIP_END], flags[F_TIME_LIMIT] = clip_end, time_limit

    _metrics(w.body_pos, w.joint_pos, w.joint_vel, w.body_vel, ref, c.inter, row[c_metrics:c_metrics + 5])


@jr.jit
def evaluate_range(lo, hi, state, table, cursor, offsets, action, prev_action, params, active, iconst, fconst,
                   obs_out, out, metric_sums):
    """:func:`evaluate_env` for environments lo..hi-1 (``cursor`` (B, 4), ``obs_out`` float32, ``out`` float64);
    ``metric_sums`` accumulates the metrics of ``active`` environments."""
    c = unpack_constants(iconst, fconst)
    w = new_workspace(c.n_contact)
    c_metrics = N_TERMS
    for b in range(lo, hi):
        evaluate_env(state[b], table, cursor[b], offsets, action[b], prev_action[b], params[b], c, w, obs_out[b],
                     out[b])
        if active[b]:
            for m in range(5):
                metric_sums[b, m] += out[b, c_metrics + m]


@jr.jit
def evaluate_batch(state, table, cursor, offsets, action, prev_action, params, active, iconst, fconst, obs_out,
                   out, metric_sums):
    """:func:`evaluate_range` over every environment, on the calling thread."""
    evaluate_range(0, state.shape[0], state, table, cursor, offsets, action, prev_action, params, active, iconst,
                   fconst, obs_out, out, metric_sums)


@numba.njit(cache=True, parallel=True, nogil=True)
def evaluate_batch_parallel(state, table, cursor, offsets, action, prev_action, params, active, iconst, fconst,
                            obs_out, out, metric_sums, n_chunks):
    """:func:`evaluate_range` over every environment, in ``n_chunks`` chunks on numba's threads."""
    n_env = state.shape[0]
    for c in numba.prange(n_chunks):
        evaluate_range(c * n_env // n_chunks, (c + 1) * n_env // n_chunks, state, table, cursor, offsets, action,
                       prev_action, params, active, iconst, fconst, obs_out, out, metric_sums)
