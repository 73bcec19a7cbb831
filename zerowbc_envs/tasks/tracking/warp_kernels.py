"""The warp kernels that :class:`~zerowbc_envs.tasks.tracking.warp_physics.WarpPhysics` launches on its worlds:
masked row copies, C MuJoCo's divergence reset between substeps, and the packing of the rows the host reads."""

from __future__ import annotations

import warp as wp


@wp.kernel
def copy_rows_where(mask: wp.array(dtype=wp.bool), source: wp.array2d(dtype=float),
                     target: wp.array2d(dtype=float)):
    world, col = wp.tid()
    if mask[world]:
        target[world, col] = source[world, col]


@wp.kernel
def reset_diverged(max_value: float, qpos0: wp.array2d(dtype=float), qpos: wp.array2d(dtype=float),
                    qvel: wp.array2d(dtype=float), qacc_warmstart: wp.array2d(dtype=float),
                    ctrl: wp.array2d(dtype=float), diverged: wp.array(dtype=int)):
    """C MuJoCo's bad-qpos/qvel check between substeps: a world with a non-finite or huge entry is reset
    to qpos0 at rest (state, warm start, control; as mj_resetData) before its next collision pass."""
    world = wp.tid()
    bad = wp.int32(0)  # a dynamic variable: the loops below set it
    for i in range(qpos.shape[1]):
        if not wp.isfinite(qpos[world, i]) or wp.abs(qpos[world, i]) > max_value:
            bad = 1
    for i in range(qvel.shape[1]):
        if not wp.isfinite(qvel[world, i]) or wp.abs(qvel[world, i]) > max_value:
            bad = 1
    if bad == 1:
        diverged[world] = 1
        for i in range(qpos.shape[1]):
            qpos[world, i] = qpos0[world % qpos0.shape[0], i]
        for i in range(qvel.shape[1]):
            qvel[world, i] = 0.0
            qacc_warmstart[world, i] = 0.0
        for i in range(ctrl.shape[1]):
            ctrl[world, i] = 0.0


@wp.kernel
def pack_rows(qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), sensordata: wp.array2d(dtype=float),
               overflow: wp.array(dtype=int), diverged: wp.array(dtype=int), rows: wp.array2d(dtype=float)):
    """rows[w] = [qpos | qvel | sensordata | overflow flags | diverged]: the host's one copy per step."""
    world, col = wp.tid()
    nq = qpos.shape[1]
    nv = qvel.shape[1]
    ns = sensordata.shape[1]
    if col < nq:
        rows[world, col] = qpos[world, col]
    elif col < nq + nv:
        rows[world, col] = qvel[world, col - nq]
    elif col < nq + nv + ns:
        rows[world, col] = sensordata[world, col - nq - nv]
    elif col == nq + nv + ns:
        rows[world, col] = float(overflow[world])
    else:
        rows[world, col] = float(diverged[world])
