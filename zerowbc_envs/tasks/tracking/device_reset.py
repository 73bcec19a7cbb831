"""Resets and pushes of a warp-backed ``TrackingCore``, drawn and written on the warp device.

:class:`DeviceResets` is ``TrackingCore.reset_envs`` and ``TrackingCore._apply_pushes`` for a batch on the
device: the curriculum's draw of clip, start bin and start frame (from the core's sampling weights,
re-read when they change), the reset noise, the reference state (:func:`reset.reference_state`, the host
reset's own source, mapped over the rows with ``torch.vmap``), the counters, the domain randomization
and the pushes' countdowns and kicks. Only the reset rows' indices cross, from the host to the device.

The draws come from a torch generator, not from the sub-environments' NumPy streams: the same
distributions as the host's resets, other streams. One difference in distribution: a randomized
reset takes one of ``DomainRandomizationConfig.device_draws`` parameter sets drawn ahead, since the
constants MuJoCo derives from masses (``mj_setConst``) are computed on the host; the host's resets
draw fresh parameters each time.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import torch

from zerowbc_envs.tasks.tracking import randomization as dr
from zerowbc_envs.tasks.tracking.reset import NOISE_DIM, WORK_DIM, reference_state
from zerowbc_envs.tasks.tracking.warp_physics import PER_WORLD_FIELDS
from zerowbc_envs.utils.torch_translate import default_dtype, torch_version


def draw_physics_sets(core, count: int, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """``count`` randomized physics parameter sets of ``core``'s model: each field of PER_WORLD_FIELDS as
    (count, ...) rows, with the constants ``mj_setConst`` derives, and the critic's (count, 7) vectors."""
    cfg, base = core.config.domain_randomization, core.model
    rng = np.random.default_rng(seed)
    model = copy.copy(base)
    data = mujoco.MjData(model)
    fields = {name: np.empty((count, *getattr(base, name).shape)) for name in PER_WORLD_FIELDS}
    vectors = np.empty((count, len(dr.nominal_params(base).vector())))
    for k in range(count):
        params = dr.sample_params(rng, cfg, base.nu)
        dr.apply_params(model, base, params)
        mujoco.mj_setConst(model, data)
        for name, rows in fields.items():
            rows[k] = getattr(model, name)
        vectors[k] = params.vector()
    return fields, vectors


class DeviceResets:
    """The reset and push draws of a :class:`~zerowbc_envs.tasks.tracking.device_step.DeviceTracking`, on its
    device; ``seed`` seeds its generator and the parameter sets."""

    def __init__(self, tracking, seed: int) -> None:
        core = tracking.core
        if core.scenes.active:
            raise ValueError("resets on the device place no scene props; reset on the host")
        self.tracking, self.core, self.device = tracking, core, tracking.device
        self.generator = torch.Generator(device=self.device)
        on = dict(device=self.device)
        self.table = torch.as_tensor(core.bank.table, dtype=torch.float64, **on)
        self.offsets = torch.as_tensor(core.bank.offsets, dtype=torch.int64, **on)
        self.lengths = torch.as_tensor(core.bank.lengths, dtype=torch.int64, **on)
        self.noise_scale = torch.as_tensor(core._reset_noise_scale, dtype=torch.float64, **on)
        self.actuators = torch.as_tensor(np.asarray(core.indices.actuators), **on)
        self.default_joint_pos = torch.as_tensor(core.default_joint_pos, dtype=torch.float64, **on)
        self.clip = torch.as_tensor(core.clip, dtype=torch.int64, **on).clone()
        self.start_bin = torch.as_tensor(core.start_bin, dtype=torch.int64, **on).clone()
        self.start_frame = torch.as_tensor(core.start_frame, dtype=torch.int64, **on).clone()
        self.push_countdown = torch.as_tensor(core.push_countdown, dtype=torch.int64, **on).clone()
        dr_cfg = core.config.domain_randomization
        self.push_scale = torch.as_tensor(np.concatenate((dr_cfg.push_lin_vel, dr_cfg.push_ang_vel)), **on)
        self._cdf_of = None  # the host array the device CDF was made from
        self._one = torch_version(reference_state)
        self._sets_seed = None
        self.seed(seed)

    def seed(self, seed: int) -> None:
        """Reseed the draws; the parameter sets are redrawn when randomization is on and the seed changed."""
        self.generator.manual_seed(seed)
        cfg = self.core.config.domain_randomization
        if cfg.enabled and seed != self._sets_seed:
            fields, vectors = draw_physics_sets(self.core, cfg.device_draws, seed)
            self.sets = {name: torch.as_tensor(rows, dtype=torch.float32, device=self.device)
                         for name, rows in fields.items()}
            self.set_vectors = torch.as_tensor(vectors, device=self.device)
            self._sets_seed = seed

    # ------------------------------------------------------------------ draws
    def _uniform(self, *shape: int) -> torch.Tensor:
        return torch.rand(shape, generator=self.generator, device=self.device, dtype=torch.float64)

    def sample_starts(self, count: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(clip, start bin, start frame) of ``count`` resets, as ``TrackingCore.sample_start`` draws them."""
        core = self.core
        if self._cdf_of is not core._sampling_cdf:  # the curriculum set new weights
            self._cdf = torch.as_tensor(core._sampling_cdf, dtype=torch.float64, device=self.device)
            self._cdf_of = core._sampling_cdf
        n_bins = core._sampling_weights.shape[1]
        flat = torch.searchsorted(self._cdf, self._uniform(count), right=True).clamp(max=self._cdf.numel() - 1)
        clip, start_bin = flat // n_bins, flat % n_bins
        last_start = (self.lengths[clip] - 1 - core.config.min_remaining_frames).clamp(min=0)
        span, edge = (last_start + 1).to(torch.float64), start_bin.to(torch.float64)  # float64, as the host's
        lo = torch.floor(edge / n_bins * span).to(torch.int64)
        hi = torch.maximum(torch.floor((edge + 1) / n_bins * span).to(torch.int64), lo + 1)
        frame = lo + torch.floor(self._uniform(count) * (hi - lo)).to(torch.int64)
        return clip, start_bin, torch.minimum(frame, hi - 1)

    def _push_intervals(self, count: int) -> torch.Tensor:
        cfg, dt = self.core.config.domain_randomization, self.core.config.control_dt
        low, high = cfg.push_interval_s
        seconds = low + (high - low) * self._uniform(count)
        return torch.round(seconds / dt).to(torch.int64).clamp(min=1)

    def _reference_states(self, clip: torch.Tensor, frame: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        core, idx = self.core, self.core.indices
        rows = self.table[self.offsets[clip] + torch.minimum(frame, self.lengths[clip] - 1)]
        noise = (2.0 * self._uniform(len(clip), NOISE_DIM) - 1.0) * self.noise_scale
        limits = core._reset_limits

        def one(row, n, work, qpos, qvel):
            self._one(row, n, limits, idx.root_qpos, idx.root_qvel, idx.joint_qpos, idx.joint_qvel, work, qpos, qvel)
            return qpos, qvel

        count, zeros = len(clip), dict(dtype=torch.float64, device=self.device)
        with default_dtype(torch.float64):
            return torch.vmap(one)(rows, noise, torch.zeros(count, WORK_DIM, **zeros),
                                   torch.zeros(count, core.model.nq, **zeros), torch.zeros(count, core.model.nv, **zeros))

    # ------------------------------------------------------------------ reset and pushes
    def reset(self, host_ids: np.ndarray, start: tuple[int, int] | None = None) -> None:
        """Reset the environments ``host_ids`` ((R,) indices): new starts (``start`` = (clip, frame) forces one),
        reference states, counters, physics parameters and push countdowns."""
        host_ids = np.asarray(host_ids, dtype=np.int64)
        if not len(host_ids):
            return
        env_ids = torch.as_tensor(host_ids, device=self.device)
        dev, core, count = self.tracking, self.core, len(host_ids)
        if start is None:
            clip, start_bin, frame = self.sample_starts(count)
        else:
            clip = torch.full((count,), int(start[0]), dtype=torch.int64, device=self.device)
            start_bin, frame = torch.zeros_like(clip), torch.full_like(clip, int(start[1]))
        self.clip[env_ids], self.start_bin[env_ids], self.start_frame[env_ids] = clip, start_bin, frame
        cfg = core.config.domain_randomization
        fields = None
        if cfg.enabled:
            pick = torch.randint(len(self.set_vectors), (count,), generator=self.generator, device=self.device)
            fields = {name: rows[pick] for name, rows in self.sets.items()}
            dev.params[env_ids] = self.set_vectors[pick].to(dev.params.dtype)
            self.push_countdown[env_ids] = self._push_intervals(count) if cfg.pushes else -1
        qpos, qvel = self._reference_states(clip, frame)
        ctrl = dev.ctrl[env_ids]
        ctrl[:, self.actuators] = self.default_joint_pos.to(ctrl.dtype)
        dev.ctrl[env_ids] = ctrl
        row_start = self.offsets[clip]
        dev.cursor[env_ids] = torch.stack((row_start, row_start + self.lengths[clip] - 1, frame,
                                           torch.zeros_like(frame)), dim=1)
        for zeroed in (dev.action, dev.prev_action, dev.metric_sums, dev.metric_steps):
            zeroed[env_ids] = 0
        dev.unstable[env_ids] = False
        core.physics.write_states(host_ids, qpos, qvel, dev.ctrl[env_ids], fields, device_ids=env_ids)

    def apply_pushes(self) -> None:
        """The due pushes of every environment (``TrackingCore._apply_pushes``): a root velocity kick, a new
        countdown; the others count down."""
        cfg = self.core.config.domain_randomization
        if not (cfg.enabled and cfg.pushes):
            return
        due = self.push_countdown == 0
        if bool(due.any()):  # one (B,) bool reduced to a flag crosses to the host
            kick = (2.0 * self._uniform(self.core.num_envs, 6) - 1.0) * self.push_scale
            self.core.physics.add_root_velocity_rows(torch.where(due[:, None], kick, 0.0))
            self.push_countdown = torch.where(due, self._push_intervals(self.core.num_envs), self.push_countdown)
        self.push_countdown = torch.where(self.push_countdown > 0, self.push_countdown - 1, self.push_countdown)

    def pull(self, host_ids: np.ndarray, index: torch.Tensor) -> None:
        """The rows' starts, parameters and countdowns into the host core (for its episode summaries)."""
        core = self.core
        for mirror, array in ((self.clip, core.clip), (self.start_bin, core.start_bin),
                              (self.start_frame, core.start_frame), (self.push_countdown, core.push_countdown),
                              (self.tracking.params, core.params_vector)):
            array[host_ids] = mirror[index].cpu().numpy()
