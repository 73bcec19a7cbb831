"""The step kernel's evaluation on a torch device: observations, reward terms, reward, flags and metrics
of a batch, from the kernel's own source.

:func:`kernel.evaluate_env` (one environment, numba) is mapped over the batch with ``torch.vmap``
after :func:`~zerowbc_envs.utils.torch_translate.torch_version` re-binds it, and every term and
helper it calls, to torch. Nothing is written twice: a reward term, failure or observation added to
the numba kernel exists here too, and the state can stay on the device it was stepped on (the warp
backend's :meth:`~zerowbc_envs.tasks.tracking.warp_physics.WarpPhysics.device_state`). The outputs
are laid out as the kernel's (:func:`kernel.output_layout`).

:func:`apply_actions` is the kernel's action step (:func:`kernel.apply_action`) on the device, the same
way. The device-stepped env (device_step.py) runs both; its resets are device_reset.py's.
"""

from __future__ import annotations

import numpy as np
import torch

from zerowbc_envs.tasks.tracking import kernel
from zerowbc_envs.utils.torch_translate import default_dtype, torch_version


def core_inputs(core, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float64,
                state: torch.Tensor | None = None) -> tuple:
    """:func:`evaluate`'s arguments for a ``TrackingCore``'s current state, as tensors on ``device``
    (``state``: rows already there, such as the warp backend's ``device_state()``, instead of the host's)."""
    rows, table, cursor, offsets, action, prev_action, params, iconst, fconst = core.evaluation_inputs()

    def on(array: np.ndarray, kind: torch.dtype) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(array), dtype=kind, device=device)

    state = on(rows, dtype) if state is None else state
    return (state, on(table, state.dtype), on(cursor, torch.int64), offsets, on(action, state.dtype),
            on(prev_action, state.dtype), on(params, state.dtype), iconst, fconst)


def apply_actions(action: torch.Tensor, bound: np.ndarray, default_joint_pos: np.ndarray, scale: np.ndarray,
                  actuator_cols: np.ndarray, cursor: torch.Tensor, current: torch.Tensor, previous: torch.Tensor,
                  ctrl: torch.Tensor, active: torch.Tensor | None = None) -> None:
    """:func:`kernel.prepare_step` on the device, in place: each active environment's action clipped into
    ``current`` (its old one into ``previous``), its PD targets into ``ctrl``, its frame and step advanced;
    the other rows are left exactly. Batched: ``action``, ``cursor`` (B, 4) int64, ``current``,
    ``previous`` (B, 29), ``ctrl`` (B, nu), ``active`` (B,) bool; shared: the kernel's host arrays.
    A non-finite action is a ``ValueError`` (one device-to-host check, as the host path raises)."""
    if not bool(torch.isfinite(action).all()):
        where = torch.nonzero(~torch.isfinite(action))[:10].tolist()
        raise ValueError(f"action has NaN or infinite values at (env, joint) indices {where}")
    one = torch_version(kernel.apply_action)
    rows = (cursor, current, previous, ctrl)
    new = tuple(r.clone() for r in rows)

    def step(a, c, cur, prev, u):
        one(a, bound, default_joint_pos, scale, actuator_cols, c, cur, prev, u)
        return c, cur, prev, u

    with default_dtype(ctrl.dtype):
        new = torch.vmap(step)(action.to(ctrl.dtype), *new)
    for row, value in zip(rows, new):
        row.copy_(value if active is None else torch.where(active.view(-1, *([1] * (row.dim() - 1))), value, row))


def workspace(batch: int, n_contact: int, dtype: torch.dtype, device: torch.device) -> kernel.Workspace:
    """Zeroed per-environment work arrays for ``batch`` environments (the kernel's thread buffers, batched)."""
    shapes = {name: tuple(n_contact if d == "n_contact" else d for d in shape)
              for name, shape in kernel.WORKSPACE_SHAPES.items()}
    return kernel.Workspace(*(torch.zeros((batch, *shapes[name]), dtype=dtype, device=device)
                              for name in kernel.Workspace._fields))


def evaluate(state: torch.Tensor, table: torch.Tensor, cursor: torch.Tensor, offsets: np.ndarray,
             action: torch.Tensor, prev_action: torch.Tensor, params: torch.Tensor, iconst: np.ndarray,
             fconst: np.ndarray, obs_dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """``(obs, out)`` for every environment, as :func:`kernel.evaluate_range` writes ``obs_out`` and ``out``.

    Batched tensors: ``state`` (B, S) rows [qpos | qvel | sensordata], ``cursor`` (B, 4) int64, ``action``,
    ``prev_action`` (B, 29), ``params`` (B, P). Shared: ``table`` (T, R) on the same device, ``offsets``,
    ``iconst`` and ``fconst`` (the kernel's packed constants, host arrays). Computed in ``state``'s dtype;
    ``obs`` in ``obs_dtype`` (the kernel's float32), ``out`` in ``state``'s dtype.
    """
    constants = kernel.unpack_constants(iconst, fconst)
    batch, dtype, device = state.shape[0], state.dtype, state.device
    if not dtype.is_floating_point:
        raise ValueError(f"state must be a float tensor, got {dtype}")
    n_cmd = offsets.shape[0] - 1
    policy_dim = kernel.obs.PROPRIO_DIM + n_cmd * kernel.obs.TARGET_DIM
    layout = kernel.output_layout(policy_dim, policy_dim + kernel.obs.CRITIC_EXTRA_DIM)
    obs = torch.zeros((batch, layout["critic"].stop), dtype=obs_dtype, device=device)
    out = torch.zeros((batch, layout["flags"].stop), dtype=dtype, device=device)
    work = workspace(batch, int(constants.n_contact), dtype, device)
    one = torch_version(kernel.evaluate_env)

    def step(s, c, a, pa, p, w, o, r):
        one(s, table, c, offsets, a, pa, p, constants, w, o, r)
        return o, r

    with default_dtype(dtype):  # Python floats beside booleans and integers take the batch's dtype
        return torch.vmap(step)(state, cursor, action, prev_action, params, work, obs, out)
