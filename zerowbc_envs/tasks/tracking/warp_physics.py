"""Batched physics on MuJoCo Warp: the interface of :class:`~zerowbc_envs.tasks.tracking.physics.BatchedPhysics`
with the B environments as B worlds of one ``mujoco_warp`` model on one warp device ("cpu" or "cuda:N").

**Step semantics.** As on the C path, every world is kept *after* ``step1`` (positions, velocities and
their sensors computed for the current state), and a control step runs ``mjw.step2`` with the new
control, ``decimation - 1`` full ``mjw.step`` calls and ``mjw.step1``: ``decimation`` physics steps,
observations read sensors of the final state, contact-force sensors (acceleration stage) hold the
values of the last substep. Where the results differ from C MuJoCo:

* warp computes in float32 (C: float64), and its ``put_model`` raises the solver tolerance to at
  least 1e-6 (the model asks 1e-8): over 25 control steps qpos agrees to ~1e-6 and qvel to ~1e-4
  (``tests/tasks/test_warp_backend.py``), not bit for bit, but a contact that starts one substep
  earlier on one backend (a foot within rounding of the floor) opens a gap of ~5e-3 rad in the
  legs (seen in 1 of 32 reset robots, ``benchmarks/throughput.py --warp``);
* worlds cannot be stepped selectively: ``step(active=mask)`` steps every world and puts the
  inactive ones back (state, warm start, time and sensors restored on the device, their derived
  quantities recomputed by one extra ``step1`` before the next step);
* divergence: C MuJoCo resets a diverging MjData itself (its bad-qpos/qvel/qacc warnings) and
  carries on from qpos0; warp does not, and a world whose positions turned NaN would fill the
  contact pool that all worlds share. A small kernel after every substep does what C MuJoCo's
  check does (qpos or qvel not finite or beyond ``mujoco.mjMAXVAL``: qpos0, zero velocity, warm
  start and control) and the world is flagged ``unstable``, as is one with warp's bad-qacc flag.
  C MuJoCo resets a bad qacc before integrating it (here: the next substep), and also zeroes the
  time and the rest of MjData;
* contacts and constraint rows live in pools preallocated by ``make_data`` (``NCONMAX`` contacts
  per world on average, shared by all worlds; ``NJMAX`` rows per world): a world whose step ran
  out of them is flagged ``unstable`` (with a warning), as its physics lost contacts.

**State changes** (``set_state``, ``refresh``, ``add_root_velocity``) write the host's row of
``buffer`` at once with C MuJoCo (``mj_forward`` / ``mj_step1`` on the environment's host MjData,
what the C path computes), and queue the world's new qpos/qvel/ctrl for the device. Queued worlds
are written in one batch before the next step (``mjw.reset_data`` masked to the reset worlds, a
masked row copy, one ``step1`` of all worlds). Contact-force entries of ``buffer`` after
``refresh``/``add_root_velocity`` keep the device's last-substep values, as the C path's
``mj_step1`` keeps them.

**Domain randomization.** The model fields that :func:`randomization.apply_params` writes and those
``mj_setConst`` derives from them (``PER_WORLD_FIELDS``) are expanded to one row per world by
``put_model(batch_sizes=...)``. ``own_model(env)`` returns a host copy as on the C path; its rows
are copied into that world at the next ``own_model``, ``set_state`` or ``refresh`` of ``env``
(uploaded before the next step), so edits made after the last of these calls are not seen.
``mj_setConst`` runs on the host copy (the core does it); the derived fields warp's physics does
not read (``UNUSED_DERIVED_FIELDS``) stay the base model's.

**Host copies.** ``buffer`` (float64, [qpos | qvel | sensordata]) is filled from one device-to-host
copy per step; :meth:`device_state` gives the same rows as a torch tensor on the device.
:meth:`step_device` takes the controls as a torch tensor on the device and copies nothing back: the
host's rows and controls lag until :meth:`sync_host`, which every host read here (``step``,
``datas``, ``refresh``) calls first, so the two kinds of step can be mixed; a direct read of
``buffer``, ``qpos``, ``qvel`` or ``unstable`` after device steps needs :meth:`sync_host` first.
``datas[i]`` is a host MjData rebuilt on access after world i stepped: qpos/qvel from ``buffer``,
the last control and time, then C ``mj_forward`` (about the cost of one C physics step, no device
transfer), for rendering and inspection. Edits to it reach the world only through ``refresh(i)``;
a reference kept across a step goes stale. :meth:`device_data` copies a world's device data
itself (``mjw.get_data_into``: every Data array of every world crosses to the host, so it costs
O(nworld) per call; for debugging).
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable, Sequence

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from zerowbc_envs.robots.g1 import G1Indices
from zerowbc_envs.tasks.tracking.physics import chunk_pool
from zerowbc_envs.tasks.tracking.warp_kernels import copy_rows_where, pack_rows, reset_diverged

logger = logging.getLogger(__name__)

# Warp's init banner and one line per kernel module loaded would flood the env's output.
if wp.config.log_level <= wp.LOG_INFO:
    wp.config.log_level = wp.LOG_WARNING

# What randomization.apply_params writes, and what mj_setConst derives from it that warp's physics
# reads (subtree masses: centre-of-mass quantities; inverse weights: constraint impedances).
RANDOMIZED_FIELDS = ("geom_friction", "body_mass", "body_ipos", "actuator_gainprm", "actuator_biasprm")
DERIVED_FIELDS = ("body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0")
PER_WORLD_FIELDS = RANDOMIZED_FIELDS + DERIVED_FIELDS
# mj_setConst also rewrites these, which warp's physics does not read: camera and light tracking
# references and the static BVH (warp's renderer; rendering here is C MuJoCo's), dof_M0 (no warp
# field), dof_length (warp's sleeping, off).
UNUSED_DERIVED_FIELDS = ("cam_poscom0", "light_poscom0", "bvh_aabb", "dof_M0", "dof_length")
# Up to this share of the worlds changing their model at once, only their rows are uploaded (a
# randomized reset of a few worlds of thousands); above it, each field's whole array in one copy.
ROW_UPLOAD_SHARE = 0.125

# Preallocated contact pool (per world on average, shared by all worlds) and constraint rows per world:
# a G1 lying on the floor touches it with about 30 geoms, 4 pyramid rows each, plus 29 joint limits.
NCONMAX = 48
NJMAX = 160
# Overflow flags of MuJoCo Warp that mean dropped contacts or constraint rows (not: the solver's iteration
# limits, which C MuJoCo reaches silently too). BROADPHASE and NARROWPHASE are pools of all worlds.
_POOL_OVERFLOWS = int(mjw.OverflowType.ALL & ~(mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS
                                               | mjw.OverflowType.BADQACC | mjw.OverflowType.NVMAX))
_FLAG_COLUMNS = 2  # overflow flags, diverged


class _HostDatas(Sequence):
    """``physics.datas``: environment i's host MjData, rebuilt from the world's state when it stepped since."""

    def __init__(self, physics: WarpPhysics) -> None:
        self._physics = physics

    def __len__(self) -> int:
        return self._physics.num_envs

    def __getitem__(self, env: int) -> mujoco.MjData:
        if not -len(self) <= env < len(self):
            raise IndexError(f"environment {env} out of range for {len(self)} environments")
        env %= len(self)
        self._physics._sync_host(env)
        return self._physics._host_datas[env]


class WarpPhysics:
    """B environments of one compiled G1 model as B MuJoCo Warp worlds, with per-world randomized fields.

    ``device``: the warp device of the worlds; ``nconmax`` / ``njmax``: ``mjw.make_data``'s contact pool
    (per world on average) and constraint rows per world.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, decimation: int, num_threads: int | None = None,
                 device: str = "cpu", nconmax: int = NCONMAX, njmax: int = NJMAX):
        if model.na:
            raise ValueError(f"the warp backend keeps no activation state on the host; this model has na={model.na}")
        if model.nmocap:
            raise ValueError(f"the warp backend does not place mocap bodies (scene props); this model has "
                             f"{model.nmocap}")
        self.base_model = model
        self.num_envs = num_envs
        self.decimation = decimation
        self.device = wp.get_device(device)
        self.models = [model] * num_envs
        self._host_datas = [mujoco.MjData(model) for _ in range(num_envs)]
        self.datas = _HostDatas(self)
        self.indices = G1Indices.from_model(model)
        # Set when a step left an environment's physics unusable; cleared by set_state.
        self.unstable = np.zeros(num_envs, dtype=bool)
        nq, nv, ns = model.nq, model.nv, model.nsensordata
        self._ncols = nq + nv + ns
        # One row per environment: [qpos | qvel | sensordata]; the named arrays are views of it.
        self.buffer = np.zeros((num_envs, self._ncols))
        self.qpos = self.buffer[:, :nq]
        self.qvel = self.buffer[:, nq:nq + nv]
        self.sensordata = self.buffer[:, nq + nv:]
        # Sensor entries of the acceleration stage (contact forces): refresh keeps the device's values.
        self._acc_columns = np.zeros(ns, dtype=bool)
        for s in np.flatnonzero(model.sensor_needstage == mujoco.mjtStage.mjSTAGE_ACC):
            self._acc_columns[model.sensor_adr[s]:model.sensor_adr[s] + model.sensor_dim[s]] = True
        with wp.ScopedDevice(self.device):
            try:
                self.warp_model = mjw.put_model(model, batch_sizes=dict.fromkeys(PER_WORLD_FIELDS, num_envs))
            except NotImplementedError as error:
                raise ValueError(f"MuJoCo Warp cannot simulate this model: {error}") from error
            # The solver's iteration limits are reached silently on the C path: no print from every kernel.
            self.warp_model.opt.warn_overflow &= ~int(mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS)
            self.warp_data = mjw.make_data(model, nworld=num_envs, nconmax=nconmax, njmax=njmax)
            self._rows = wp.zeros((num_envs, self._ncols + _FLAG_COLUMNS), dtype=float)
            self._diverged = wp.zeros(num_envs, dtype=int)
            self._qpos_in = wp.zeros((num_envs, nq), dtype=float)
            self._qvel_in = wp.zeros((num_envs, nv), dtype=float)
            self._ctrl_in = wp.zeros((num_envs, model.nu), dtype=float)
            self._sensors_in = wp.zeros((num_envs, ns), dtype=float)
            self._sensor_mask = wp.zeros(num_envs, dtype=wp.bool)
            self._write_mask = wp.zeros(num_envs, dtype=wp.bool)
            self._reset_mask = wp.zeros(num_envs, dtype=wp.bool)
            self._keep_mask = wp.zeros(num_envs, dtype=wp.bool)
            d = self.warp_data
            # What an inactive world gets back after a step (time as a one-column table).
            self._kept = [(wp.zeros_like(a), a) for a in (d.qpos, d.qvel, d.qacc_warmstart, d.sensordata,
                                                           d.time.reshape((num_envs, 1)))]
        # Host rows of the per-world model fields (float32, as on the device), uploaded when changed.
        self._field_rows = {name: getattr(self.warp_model, name).numpy().copy() for name in PER_WORLD_FIELDS}
        self._models_to_push: set[int] = set()
        # Worlds waiting for their new state: host staging rows and masks.
        self._pending_qpos = np.zeros((num_envs, nq), dtype=np.float32)
        self._pending_qvel = np.zeros((num_envs, nv), dtype=np.float32)
        self._pending_write = np.zeros(num_envs, dtype=bool)
        self._pending_reset = np.zeros(num_envs, dtype=bool)
        # Reset worlds whose sensors become the host's mj_forward values after the next step1 (the device's
        # step1 leaves the acceleration stage, contact forces, at reset_data's zeros).
        self._pending_sensors = np.zeros((num_envs, ns), dtype=np.float32)
        self._host_sensor_rows = np.zeros(num_envs, dtype=bool)
        self._flags_valid = np.zeros(num_envs, dtype=bool)  # the packed flags are this world's last step's
        self._needs_step1 = True  # make_data's worlds have nothing computed
        self._ctrl = np.zeros((num_envs, model.nu), dtype=np.float32)
        self._time = np.zeros(num_envs)
        self._synced = np.zeros(num_envs, dtype=bool)  # host MjData matches the world
        self._host_stale = False  # step_device ran: buffer and _ctrl lag the device until sync_host
        self._rows_current = False  # _rows hold the worlds' present qpos/qvel/sensors (set by _pack)
        self._device_model_rows = False  # write_states changed model rows: the host's _field_rows lag them
        self._control_dt = decimation * model.opt.timestep
        self._pool = None
        self.set_num_threads(num_threads)

    # ------------------------------------------------------------------ the BatchedPhysics interface
    def set_num_threads(self, num_threads: int | None) -> None:
        """Threads that run ``step``'s ``after_chunk`` on chunks of the batch (None: one per core)."""
        self.close()
        self.num_threads, self._pool, self._bounds = chunk_pool(num_threads, self.num_envs)

    def const_data(self, env: int) -> mujoco.MjData:
        """A host MjData of environment ``env`` that ``mj_setConst`` may use as its scratch space (the world's
        next ``set_state`` replaces its contents), without copying the device's rows."""
        self._synced[env] = False
        return self._host_datas[env]

    def own_model(self, env: int) -> mujoco.MjModel:
        """A private host copy of the model for environment ``env`` (domain randomization); its
        per-world fields reach the world at the next step (see the module doc)."""
        if self.models[env] is self.base_model:
            self.models[env] = copy.copy(self.base_model)  # MjModel's copy is a deep copy
        self._models_to_push.add(env)
        return self.models[env]

    def set_state(self, env: int, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray,
                  mocap: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Place environment ``env`` in a state; its ``buffer`` row is computed now (C ``mj_forward``),
        the world takes the state before the next step. Mocap bodies are refused at construction."""
        if mocap is not None and np.size(mocap[0]):
            raise ValueError("the warp backend has no mocap bodies to place")
        model, data = self.models[env], self._host_datas[env]
        mujoco.mj_resetData(model, data)
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        data.ctrl[:] = ctrl
        mujoco.mj_forward(model, data)
        self.unstable[env] = False
        self._time[env] = 0.0
        self.buffer[env] = np.concatenate((data.qpos, data.qvel, data.sensordata))
        self._queue(env, reset=True)

    def add_root_velocity(self, env: int, delta: np.ndarray) -> None:
        """Velocity kick on the floating base (a push); recomputes velocity-stage quantities."""
        self.datas[env].qvel[self.indices.root_qvel] += delta
        self.refresh(env)

    def refresh(self, env: int) -> None:
        """Take environment ``env``'s host MjData (``datas[env]``, edited in place by the caller) as the
        world's new qpos/qvel/ctrl; recomputes position- and velocity-stage quantities."""
        self._sync_host(env)
        model, data = self.models[env], self._host_datas[env]
        mujoco.mj_step1(model, data)
        nq, nv = model.nq, model.nv
        row = self.buffer[env]
        row[:nq] = data.qpos
        row[nq:nq + nv] = data.qvel
        np.copyto(row[nq + nv:], data.sensordata, where=~self._acc_columns)
        self._queue(env, reset=False)

    def step(self, ctrl: np.ndarray, active: np.ndarray | None = None,
             after_chunk: Callable[[int, int], None] | None = None) -> None:
        """Advance the ``active`` environments (all when None) by one control step with controls ``ctrl`` (B, nu).

        ``after_chunk(lo, hi)``, when given, runs once per thread chunk of the batch after the
        whole batch was stepped and copied to ``buffer``.
        """
        ctrl = np.asarray(ctrl)
        self.sync_host()  # rows that this step leaves alone keep their host copy
        if active is not None and active.all():
            active = None
        if active is None or active.any():
            stepped = np.ones(self.num_envs, dtype=bool) if active is None else np.asarray(active, dtype=bool)
            with wp.ScopedDevice(self.device):
                self._advance(ctrl, None if active is None else stepped)
                rows = self._download()
            np.copyto(self.buffer, rows[:, :self._ncols], where=stepped[:, None])
            self._flags_valid |= stepped
            self._time[stepped] += self._control_dt
            self._synced[stepped] = False
            self._check_stable(rows, stepped)
        if after_chunk is not None:
            self._run_chunks(after_chunk)

    def step_device(self, ctrl):
        """Advance every world by one control step with controls ``ctrl`` (B, nu), a torch tensor on the warp
        device; nothing crosses to the host. Returns (B,) bool on the device: the worlds that diverged (reset on
        the device) or overflowed a pool this step, the ``unstable`` of :meth:`step`. ``buffer`` and the host
        MjDatas are brought up to date by :meth:`sync_host` (what every host read here calls first)."""
        import torch

        with wp.ScopedDevice(self.device):
            self._flush()
            wp.copy(self.warp_data.ctrl, wp.from_torch(ctrl.detach().to(torch.float32).contiguous()))
            self._advance_all()
            self._pack()
        self._time += self._control_dt
        self._synced[:] = False
        self._flags_valid[:] = True
        self._host_stale = True
        flags = wp.to_torch(self._rows)[:, self._ncols:]
        overflow = flags[:, 0].to(torch.int64)
        return (flags[:, 1] != 0) | (overflow & int(mjw.OverflowType.BADQACC) != 0) | (overflow & _POOL_OVERFLOWS != 0)

    def add_root_velocity_device(self, env: int, delta: np.ndarray) -> None:
        """:meth:`add_root_velocity` on the device (no host sync): the kick is added to the world's qvel there
        and every world's velocity-stage quantities are recomputed before the next step. Until that step,
        ``buffer`` and ``datas`` (after :meth:`sync_host`) show the world before the kick."""
        import torch

        with wp.ScopedDevice(self.device):
            self._upload()  # a queued state comes first, as on the host; one step1 follows before the step
            qvel = wp.to_torch(self.warp_data.qvel)
            columns = torch.as_tensor(np.asarray(self.indices.root_qvel), device=qvel.device)
            # Summed in float64 and rounded once, as the host path's kick reaches the world.
            kick = torch.as_tensor(delta, dtype=torch.float64, device=qvel.device)
            qvel[env, columns] = (qvel[env, columns].double() + kick).to(qvel.dtype)
        self._needs_step1 = True
        self._synced[env] = False
        self._host_stale = True

    def write_states(self, env_ids: np.ndarray, qpos, qvel, ctrl, fields: dict | None = None,
                     device_ids=None) -> None:
        """:meth:`set_state` of the worlds ``env_ids`` ((R,) host indices; ``device_ids``: the same on the device,
        when the caller holds them already) on the device, with
        ``qpos`` (R, nq), ``qvel`` (R, nv), ``ctrl`` (R, nu) tensors there, and optionally new per-world model
        rows (``fields``: name -> (R, ...) tensor, names of PER_WORLD_FIELDS). Their other state is reset as
        ``mjw.reset_data`` resets it and their sensors are ``mjw.forward``'s; the other worlds are unchanged.
        With ``fields``, the host's ``models`` of those worlds become the base model again and no longer
        describe them (a host model queued before is dropped, so that it cannot overwrite these rows)."""
        import torch

        host_ids = np.asarray(env_ids, dtype=np.int64)
        # A copy to the device (none when given), no sync back.
        env_ids = torch.as_tensor(host_ids, device=qpos.device) if device_ids is None else device_ids
        with wp.ScopedDevice(self.device):
            self._flush()  # a state queued on the host is older than this one
            m, d = self.warp_model, self.warp_data
            for name, rows in (fields or {}).items():
                if name not in PER_WORLD_FIELDS:
                    raise ValueError(f"{name!r} is not a per-world model field ({', '.join(PER_WORLD_FIELDS)})")
                wp.to_torch(getattr(m, name))[env_ids] = rows.to(torch.float32)
                self._device_model_rows = True
            if fields:
                for env in host_ids.tolist():
                    self.models[env] = self.base_model
                    self._models_to_push.discard(env)
            mask = torch.zeros(self.num_envs, dtype=torch.bool, device=env_ids.device)
            mask[env_ids] = True
            mjw.reset_data(m, d, reset=wp.from_torch(mask))
            for target, rows in ((d.qpos, qpos), (d.qvel, qvel), (d.ctrl, ctrl)):
                wp.to_torch(target)[env_ids] = rows.to(torch.float32)
            # forward recomputes every world; the others keep their sensors of the last step, as on the host.
            sensors = wp.to_torch(d.sensordata)
            kept = sensors.clone()
            mjw.forward(m, d)
            sensors.copy_(torch.where(mask[:, None], sensors, kept))
            # forward need not leave everything step1 does (the factored mass matrix): step1 before the step.
            self._needs_step1 = True
            self._pack()  # device_state and sync_host read the new rows
        self.unstable[host_ids] = False
        self._flags_valid[host_ids] = False
        self._time[host_ids] = 0.0
        self._synced[host_ids] = False
        self._host_stale = True

    def add_root_velocity_rows(self, delta) -> None:
        """:meth:`add_root_velocity_device` of every world at once: ``delta`` (B, 6) on the warp device, rows of
        zeros for the worlds not kicked (their velocities stay exact)."""
        import torch

        with wp.ScopedDevice(self.device):
            self._upload()
            qvel = wp.to_torch(self.warp_data.qvel)
            columns = torch.as_tensor(np.asarray(self.indices.root_qvel), device=qvel.device)
            qvel[:, columns] = (qvel[:, columns].double() + delta.double()).to(qvel.dtype)
        self._needs_step1 = True
        self._synced[:] = False
        self._host_stale = True

    def sync_host(self) -> None:
        """After :meth:`step_device`: copy the device's rows into ``buffer`` and its controls into the host's
        (one transfer of every world), except for worlds with a queued state; flag the worlds that diverged or
        overflowed in the last step in ``unstable``."""
        if not self._host_stale:
            return
        self._host_stale = False
        with wp.ScopedDevice(self.device):
            rows, ctrl = self._rows.numpy(), self.warp_data.ctrl.numpy()
        fresh = ~self._pending_write  # a queued state (a reset since) is newer than the device's row
        np.copyto(self.buffer, rows[:, :self._ncols], where=fresh[:, None])
        self._ctrl[fresh] = ctrl[fresh]
        self._check_stable(rows, fresh & self._flags_valid)  # not a reset world's flags of before its reset
        self._flags_valid[:] = False  # reported once

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    # ------------------------------------------------------------------ device access
    def device_state(self):
        """(B, nq + nv + nsensordata) torch tensor on the warp device: the rows of ``buffer`` as the
        device holds them (float32), a view that later steps update. Queued state changes are applied
        first; right after a reset a world's sensors are the host's ``mj_forward`` values, as in ``buffer``."""
        with wp.ScopedDevice(self.device):
            self._flush()
            if not self._rows_current:  # step_device packed them, and nothing changed since
                self._pack()
        return wp.to_torch(self._rows)[:, :self._ncols]

    def device_data(self, env: int) -> mujoco.MjData:
        """A new host MjData holding world ``env``'s device data (``mjw.get_data_into``; O(nworld) transfer)."""
        with wp.ScopedDevice(self.device):
            self._flush()
            data = mujoco.MjData(self.models[env])
            mjw.get_data_into(data, self.models[env], self.warp_data, world_id=env)
        return data

    # ------------------------------------------------------------------ internals
    def _queue(self, env: int, reset: bool) -> None:
        """Stage the host MjData's qpos/qvel/ctrl for the world (and a reset of its other state)."""
        data = self._host_datas[env]
        self._pending_qpos[env] = data.qpos
        self._pending_qvel[env] = data.qvel
        self._ctrl[env] = data.ctrl
        self._pending_write[env] = True
        self._pending_reset[env] |= reset
        if reset:
            self._pending_sensors[env] = self.sensordata[env]
            self._flags_valid[env] = False
        self._synced[env] = True
        if self.models[env] is not self.base_model:
            self._models_to_push.add(env)

    def _flush(self) -> None:
        """Give the device the queued model rows and states; afterwards every world is post-step1."""
        m, d = self.warp_model, self.warp_data
        self._upload()
        if self._needs_step1:
            # Recomputes every world; for those already post-step1 it changes nothing step2 reads.
            mjw.step1(m, d)
            self._needs_step1 = False
            self._rows_current = False
        if self._host_sensor_rows.any():
            self._sensor_mask.assign(self._host_sensor_rows)
            self._sensors_in.assign(self._pending_sensors)
            wp.launch(copy_rows_where, dim=self._sensors_in.shape, inputs=[self._sensor_mask, self._sensors_in,
                                                                            d.sensordata])
            self._host_sensor_rows[:] = False

    def _upload(self) -> None:
        """Give the device the queued model rows and states (their step1 is left to :meth:`_flush`)."""
        m, d = self.warp_model, self.warp_data
        if self._models_to_push:
            envs = sorted(int(env) for env in self._models_to_push)  # numpy ints break warp slicing
            for env in envs:
                for name, rows in self._field_rows.items():
                    rows[env] = getattr(self.models[env], name)
            # Rows that write_states changed on the device are not in _field_rows: never upload whole arrays then.
            by_row = self._device_model_rows or len(envs) <= ROW_UPLOAD_SHARE * self.num_envs
            for name, rows in self._field_rows.items():
                device_rows = getattr(m, name)
                if by_row:
                    for env in envs:
                        device_rows[env:env + 1].assign(rows[env:env + 1])
                else:
                    device_rows.assign(rows)
            self._models_to_push.clear()
        if self._pending_write.any():
            if self._pending_reset.any():
                # mj_resetData's counterpart: zero warm start, time, forces, sensors of those worlds.
                self._reset_mask.assign(self._pending_reset)
                mjw.reset_data(m, d, reset=self._reset_mask)
            self._write_mask.assign(self._pending_write)
            self._qpos_in.assign(self._pending_qpos)
            self._qvel_in.assign(self._pending_qvel)
            self._ctrl_in.assign(self._ctrl)  # only the written worlds' rows are copied (reset_data zeroed theirs)
            for source, target in ((self._qpos_in, d.qpos), (self._qvel_in, d.qvel), (self._ctrl_in, d.ctrl)):
                wp.launch(copy_rows_where, dim=source.shape, inputs=[self._write_mask, source, target])
            self._host_sensor_rows |= self._pending_reset
            self._pending_write[:] = False
            self._pending_reset[:] = False
            self._needs_step1 = True

    def _advance(self, ctrl: np.ndarray, active: np.ndarray | None) -> None:
        d = self.warp_data
        self._flush()
        if active is None:
            self._ctrl[:] = ctrl
        else:
            self._ctrl[active] = ctrl[active]
            for kept, live in self._kept:
                wp.copy(kept, live)
        d.ctrl.assign(self._ctrl)
        self._advance_all()
        if active is not None:
            # The inactive worlds were stepped with the rest (warp steps all): put them back.
            self._keep_mask.assign(~active)
            for kept, live in self._kept:
                wp.launch(copy_rows_where, dim=live.shape, inputs=[self._keep_mask, kept, live])
            self._needs_step1 = True

    def _advance_all(self) -> None:
        """Every world by one control step from the controls already on the device."""
        m, d = self.warp_model, self.warp_data
        self._rows_current = False
        d.overflow.zero_()  # the flags read after this step are this step's
        self._diverged.zero_()
        mjw.step2(m, d)
        self._check_diverged()
        for _ in range(self.decimation - 1):
            mjw.step(m, d)
            self._check_diverged()
        mjw.step1(m, d)

    def _check_diverged(self) -> None:
        d = self.warp_data
        wp.launch(reset_diverged, dim=self.num_envs, inputs=[mujoco.mjMAXVAL, self.warp_model.qpos0, d.qpos, d.qvel,
                                                              d.qacc_warmstart, d.ctrl, self._diverged])

    def _pack(self) -> None:
        self._rows_current = True
        d = self.warp_data
        wp.launch(pack_rows, dim=self._rows.shape,
                  inputs=[d.qpos, d.qvel, d.sensordata, d.overflow, self._diverged, self._rows])

    def _download(self) -> np.ndarray:
        self._pack()
        return self._rows.numpy()  # the one device-to-host copy of the step (a view on the CPU device)

    def _check_stable(self, rows: np.ndarray, stepped: np.ndarray) -> None:
        """Flag the worlds that diverged (reset on the device, as C MuJoCo resets them) or lost contacts or
        constraint rows to a full pool."""
        flags = rows[:, self._ncols].astype(np.int64)
        diverged = stepped & ((rows[:, self._ncols + 1] != 0) | (flags & int(mjw.OverflowType.BADQACC) != 0))
        overflowed = stepped & (flags & _POOL_OVERFLOWS != 0)
        if overflowed.any():
            logger.warning("MuJoCo Warp contact or constraint pools overflowed in environments %s (flags %s; "
                           "nconmax/njmax of WarpPhysics)", np.flatnonzero(overflowed).tolist(),
                           sorted({int(f) for f in flags[overflowed]}))
        self._ctrl[diverged] = 0.0  # as the device's reset left them
        self.unstable |= diverged | overflowed

    def _sync_host(self, env: int) -> None:
        self.sync_host()
        if self._synced[env]:
            return
        data = self._host_datas[env]
        data.qpos[:] = self.qpos[env]
        data.qvel[:] = self.qvel[env]
        data.ctrl[:] = self._ctrl[env]
        data.time = self._time[env]
        mujoco.mj_forward(self.models[env], data)
        self._synced[env] = True

    def _run_chunks(self, after_chunk: Callable[[int, int], None]) -> None:
        bounds = self._bounds
        if self._pool is None:
            after_chunk(0, self.num_envs)
        else:
            list(self._pool.map(lambda c: after_chunk(bounds[c], bounds[c + 1]), range(len(bounds) - 1)))
