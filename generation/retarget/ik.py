"""Retargeting a human motion (SMPL rotations, or the 22 SMPL joint positions) to the G1 with mink.

Steps 1-3 (the human side) live in :mod:`generation.retarget.human`; this module plans the feet and
runs the IK.

:meth:`Retargeter.retarget` runs, for one motion:

1. **Human kinematics** in the Z-up world: an :class:`SMPLMotion` through neutral forward kinematics
   (positions and every joint's orientation); a joint-position motion (HumanML3D's ``new_joints``)
   as given, with the pelvis frame estimated from the hips and spine, the chest frame from the
   shoulders and neck, and each foot's from ankle -> toe and the pelvis's left (so the heading
   comes from the hips and shoulders); the other joints get position tasks only.
2. **Resampling** to ``config.fps`` (50): positions lerped, orientations slerped.
3. **Scaling** (:func:`scale_human`, see :mod:`generation.retarget.mapping`): segment by segment
   from the pelvis with the per-body factors and the human height ratio; the pelvis translation by
   the leg factor horizontally and the pelvis-height ratio vertically, about the human's flat-stance
   ankle height, which is put at the G1's (3.5 cm); the feet heights likewise. These *scaled human targets* are also the
   clip's ``g_inter`` (root = pelvis, wrists, feet = ankles; velocities by central differences;
   root angular velocity from the human pelvis orientation), as the paper specifies.
4. **Contacts** from the scaled human feet (height and speed), and the **foot plan**: during a
   contact phase a G1 foot is pinned flat on the floor at the phase's mean position and heading,
   with blending in and out; any foot target is raised so that no contact point is below the floor.
5. **Differential IK**, one weighted stage (root and feet heavy, wrists next; see
   :func:`generation.retarget.mapping.default_weights`): per frame, Gauss-Newton steps with daqp
   under hard joint limits and a joint speed limit (:class:`JointStepLimit`), warm-started from the
   previous frame, until the weighted RMS position error improves by less than ``tolerance`` or
   ``max_iterations`` (GMR's rule); a posture task holds the arm twist and wrists near the default
   pose. GMR's second stage is left out: one weighted stage already meets the accuracy targets
   (see ``benchmarks/retarget_speed.py``), and a second would roughly double the IK work.
6. **Ground contact**: the root height is shifted per frame so that the lowest contact point of the
   stance feet is on the floor (interpolated between contacts, smoothed, never letting any foot
   below it); stance frames whose foot still strays from its pin are re-solved with the foot held.
7. **Clip**: :func:`clip_from_joint_angles` (joint and root velocities by finite differences, body
   poses and velocities by G1 forward kinematics) with the human-derived ``g_inter``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mink
import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d

from generation.retarget import mapping
from generation.retarget.human import (  # steps 1-3 of the module docstring
    FOOT_INDEX,
    RetargetError,
    ScaledHuman,
    check_skeleton,
    human_g_inter,
    human_kinematics,
    motion_name,
    resample_human,
    scale_human,
)
from generation.retarget.mapping import CORRESPONDENCE, FOOT_KEYS, RetargetConfig
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.motion.kinematics import clip_from_joint_angles, default_model
from zerowbc_envs.robots.g1 import FOOT_BODIES, G1Indices
from zerowbc_envs.robots.g1_data import JOINT_NAMES, default_joint_pos
from zerowbc_envs.utils import rotations as rot

logger = logging.getLogger(__name__)

# The first frame starts from the default pose, so it may take this many times max_iterations.
_FIRST_FRAME_ITERATIONS = 5
# Pinned feet are held this much harder again while a frame is repaired.
_REPAIR_COST_SCALE = 4.0


# ---------------------------------------------------------------------------- contacts and the foot plan
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) of the True runs of a 1-d mask."""
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def clean_contacts(mask: np.ndarray, min_frames: int, max_gap: int) -> np.ndarray:
    """Fill gaps of up to ``max_gap`` frames inside contact, then drop contacts shorter than ``min_frames``."""
    mask = np.asarray(mask, dtype=bool).copy()
    for a, b in _runs(~mask):
        if a > 0 and b < len(mask) - 1 and b - a + 1 <= max_gap:
            mask[a:b + 1] = True
    for a, b in _runs(mask):
        if b - a + 1 < min_frames:
            mask[a:b + 1] = False
    return mask


def detect_contacts(scaled: ScaledHuman, config: RetargetConfig, ankle_height: float) -> np.ndarray:
    """(T, 2) bool: the scaled human ankle is low (above the flat-foot height) and slow, per foot."""
    feet = scaled.positions[:, list(FOOT_INDEX)]
    speed = np.linalg.norm(np.gradient(feet[..., :2], 1.0 / scaled.fps, axis=0), axis=-1)
    raw = (feet[..., 2] - ankle_height < config.contact_height) & (speed < config.contact_speed)
    return np.stack([clean_contacts(raw[:, f], config.min_contact_frames, config.max_gap_frames)
                     for f in range(2)], axis=1)


def _yaw(quats: np.ndarray) -> np.ndarray:
    x_axis = rot.quat_rotate(quats, np.broadcast_to([1.0, 0.0, 0.0], quats.shape[:-1] + (3,)))
    return np.arctan2(x_axis[..., 1], x_axis[..., 0])


def lowest_point(pos: np.ndarray, quat: np.ndarray, spheres: np.ndarray, radius: float) -> np.ndarray:
    """(...,) height of the lowest contact point of a foot at poses ``pos`` (..., 3), ``quat`` (..., 4)."""
    centres = rot.quat_rotate(quat[..., None, :], np.broadcast_to(spheres, quat.shape[:-1] + spheres.shape))
    return pos[..., 2] + centres[..., 2].min(axis=-1) - radius


@dataclass(frozen=True)
class FootPlan:
    """Per-frame foot targets (T, 2, ...), their pin weight (T, 2) in [0, 1] and the pins."""

    pos: np.ndarray  # (T, 2, 3)
    quat: np.ndarray  # (T, 2, 4)
    pin_weight: np.ndarray  # (T, 2): 1 in contact, blending to 0 outside
    pins: list[list[tuple[int, int, np.ndarray, np.ndarray]]]  # per foot: (start, end, pos (3,), quat (4,))


def plan_feet(scaled: ScaledHuman, contacts: np.ndarray, config: RetargetConfig,
              calibration: mapping.Calibration) -> FootPlan:
    """Pin each contact phase flat at its mean position and heading; blend; keep every target above the floor."""
    t = scaled.num_frames
    free_pos = scaled.positions[:, list(FOOT_INDEX)].copy()
    free_quat = scaled.quats[:, list(FOOT_INDEX)].copy()
    pos, quat = free_pos.copy(), free_quat.copy()
    weight = np.zeros((t, 2))
    pins: list[list[tuple[int, int, np.ndarray, np.ndarray]]] = [[], []]
    frames = np.arange(t)
    blend = config.blend_frames
    for f in range(2):
        pin_pos = np.zeros((t, 3))
        pin_quat = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1))
        for a, b in _runs(contacts[:, f]):
            yaw = _yaw(free_quat[a:b + 1, f])
            heading = float(np.arctan2(np.sin(yaw).mean(), np.cos(yaw).mean()))
            p = np.array([*free_pos[a:b + 1, f, :2].mean(axis=0), calibration.ankle_height])
            q = rot.yaw_quat(np.array(heading))
            pins[f].append((a, b, p, q))
            # Weight 1 on [a, b], smoothstep ramps over `blend` frames on either side.
            distance = np.maximum(np.maximum(a - frames, frames - b), 0)
            w = np.clip(1.0 - distance / (blend + 1.0), 0.0, 1.0)
            w = w * w * (3.0 - 2.0 * w)
            better = w > weight[:, f]
            weight[better, f] = w[better]
            pin_pos[better] = p
            pin_quat[better] = q
        w = weight[:, f]
        pos[:, f] = (1.0 - w[:, None]) * free_pos[:, f] + w[:, None] * pin_pos
        quat[:, f] = rot.quat_slerp(free_quat[:, f], pin_quat, w)
    for f in range(2):
        low = lowest_point(pos[:, f], quat[:, f], calibration.foot_spheres[f], calibration.foot_radius)
        pos[:, f, 2] -= np.minimum(low, 0.0)
    return FootPlan(pos, quat, weight, pins)


# ---------------------------------------------------------------------------- the result
@dataclass
class RetargetResult:
    """A retargeted clip, its quality report, and what was derived on the way (for analysis and tests)."""

    clip: MotionClip
    report: dict[str, Any]
    targets: ScaledHuman
    contacts: np.ndarray  # (T, 2) bool, left and right foot
    feet: FootPlan
    root_shift: np.ndarray  # (T,) vertical root correction applied (m)
    iterations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # (T,) IK steps per frame


# ---------------------------------------------------------------------------- the IK
class JointStepLimit(mink.Limit):
    """Keep every hinge joint within ``step`` (rad) of where the frame started: a joint speed limit.

    ``G dq <= h`` with rows ``+dq_j <= start_j + step - q_j`` and ``-dq_j <= q_j - start_j + step`` for the
    hinge DoFs; :meth:`start` records the frame's starting configuration (``step = inf`` disables it).
    """

    def __init__(self, model: mujoco.MjModel, qpos_ids: np.ndarray, dof_ids: np.ndarray, step: float):
        selection = np.zeros((len(dof_ids), model.nv))
        selection[np.arange(len(dof_ids)), dof_ids] = 1.0
        self.G = np.vstack((selection, -selection))
        self.qpos_ids = qpos_ids
        self.step = float(step)
        self.origin = np.zeros(len(qpos_ids))
        self.active = False

    def start(self, q: np.ndarray, active: bool = True) -> None:
        self.origin = q[self.qpos_ids].copy()
        self.active = active and np.isfinite(self.step)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.Constraint:
        del dt  # the bound is per frame, not per time step
        if not self.active:
            return mink.Constraint()
        offset = configuration.q[self.qpos_ids] - self.origin
        return mink.Constraint(G=self.G, h=np.concatenate((self.step - offset, self.step + offset)))


@dataclass
class _Task:
    task: mink.FrameTask
    key: int  # index into KEYS
    body: int  # MuJoCo body id
    position_cost: float
    orientation_cost: float
    is_foot: int  # -1 or the foot index


class Retargeter:
    """SMPL / joint-position motions to G1 :class:`MotionClip` s (see the module docstring).

    One instance keeps its mink configuration and tasks and can retarget many motions in turn
    (not thread-safe). ``model``: the G1 (default: the built-in one, :func:`default_model`).
    """

    def __init__(self, config: RetargetConfig | None = None, model: mujoco.MjModel | None = None):
        self.config = config or RetargetConfig()
        self.model = default_model() if model is None else model
        self.indices = G1Indices.from_model(self.model)
        self.calibration = mapping.calibrate(self.model)
        self.configuration = mink.Configuration(self.model)
        self.step_limit = JointStepLimit(self.model, self.indices.joint_qpos, self.indices.joint_qvel,
                                         self.config.max_joint_speed / self.config.fps)
        self.limits = [mink.ConfigurationLimit(self.model), self.step_limit]
        self._task_sets: dict[tuple[bool, ...], list[_Task]] = {}
        # The posture task: a weak pull to the default pose, stronger on the arm twist and the wrist.
        cost = np.full(self.model.nv, self.config.posture_cost)
        for name in mapping.TWIST_JOINTS:
            cost[self.indices.joint_qvel[JOINT_NAMES.index(name)]] = self.config.twist_posture_cost
        self.posture = mink.PostureTask(self.model, cost=cost)
        self.posture.set_target(self._default_q(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
        # Temporal regularization: the hinge joints pulled towards the previous frame's solution.
        temporal = np.zeros(self.model.nv)
        temporal[self.indices.joint_qvel] = self.config.temporal_cost
        self.temporal = mink.PostureTask(self.model, cost=temporal) if self.config.temporal_cost > 0 else None
        self._previous: np.ndarray | None = None  # the temporal task's target: the previous frame's solution
        self._foot_bodies = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in FOOT_BODIES])

    # -- setup
    def _default_q(self, root_pos: np.ndarray, root_quat: np.ndarray) -> np.ndarray:
        q = self.model.qpos0.copy()
        q[self.indices.root_qpos] = (*root_pos, *root_quat)
        q[self.indices.joint_qpos] = default_joint_pos()
        return q

    def _tasks(self, has_orientation: np.ndarray) -> list[_Task]:
        """The frame tasks for one kind of input (which keys have orientation targets), cached."""
        cache_key = tuple(bool(x) for x in has_orientation)
        if cache_key in self._task_sets:
            return self._task_sets[cache_key]
        tasks = []
        for i, c in enumerate(CORRESPONDENCE):
            weights = self.config.weights[c.key]
            position = weights.position if c.position_body else 0.0
            orientation = weights.orientation if has_orientation[i] else 0.0
            foot = FOOT_KEYS.index(c.key) if c.key in FOOT_KEYS else -1
            parts = [(c.position_body, position, orientation if c.orientation_body == c.position_body else 0.0)]
            if c.orientation_body != c.position_body:
                parts.append((c.orientation_body, 0.0, orientation))
            for body, p_cost, o_cost in parts:
                if body is None or (p_cost == 0 and o_cost == 0):
                    continue
                task = mink.FrameTask(body, "body", position_cost=p_cost, orientation_cost=o_cost)
                body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
                tasks.append(_Task(task, i, body_id, p_cost, o_cost, foot))
        self._task_sets[cache_key] = tasks
        return tasks

    # -- the main entry
    def retarget(self, motion: Any, support_height: Callable[[np.ndarray], np.ndarray] | None = None
                 ) -> RetargetResult:
        """Retarget one motion: an SMPLMotion, or anything with ``fps``, ``joints`` (T, 22, 3), ``name``, ``text``.

        ``support_height(xy (N, 2)) -> (N,)``: the scene's support surface under a point (default:
        the floor), for the report's floating check.
        """
        start = time.perf_counter()
        human = resample_human(human_kinematics(motion), self.config.fps)
        if human.num_frames < 2:
            raise RetargetError(f"{motion_name(motion)}: a motion needs at least 2 frames")
        check_skeleton(human, motion_name(motion))
        scaled = scale_human(human, self.config, self.calibration)
        if not (np.all(np.isfinite(scaled.positions)) and np.all(np.isfinite(scaled.quats))):
            raise RetargetError(f"{motion_name(motion)}: the scaled targets are not finite (degenerate joint positions?)")
        contacts = detect_contacts(scaled, self.config, self.calibration.ankle_height)
        feet = plan_feet(scaled, contacts, self.config, self.calibration)
        tasks = self._tasks(scaled.has_orientation)
        try:
            qpos, iterations = self._solve(scaled, feet, tasks)
        except mink.NoSolutionFound as error:
            raise RetargetError(f"{motion_name(motion)}: the IK found no solution ({error})") from error
        foot_xy, low = self._foot_state(qpos)
        shift = ground_shift(low, contacts, self.config.ground_smoothing_frames)
        qpos[:, self.indices.root_qpos[2]] += shift
        repaired = self._repair(qpos, scaled, feet, contacts, shift, tasks, foot_xy, low + shift[:, None])
        solve_seconds = time.perf_counter() - start
        joint_pos = qpos[:, self.indices.joint_qpos]
        lo, hi = self.model.jnt_range[self.indices.joint_ids].T
        joint_pos = np.clip(joint_pos, lo, hi)  # the QP keeps them inside; this removes round-off only
        clip = clip_from_joint_angles(
            self.config.fps, joint_pos, qpos[:, self.indices.root_qpos[:3]], qpos[:, self.indices.root_qpos[3:]],
            g_inter=human_g_inter(scaled), name=str(getattr(motion, "name", "") or ""),
            text=str(getattr(motion, "text", "") or ""), source=str(getattr(motion, "source", "") or ""),
            model=self.model,
        )
        seconds = time.perf_counter() - start
        from generation.retarget.report import clip_metrics  # report imports this module

        report = clip_metrics(clip, scaled, contacts, self.calibration, self.model, support_height)
        report.update(
            name=clip.name, input="smpl" if human.from_rotations else "joints", frames=clip.num_frames,
            seconds=seconds, solve_seconds=solve_seconds, frames_per_second=clip.num_frames / max(seconds, 1e-12),
            iterations_mean=float(iterations.mean()), repaired_frames=int(repaired),
            human_height=scaled.height, root_shift_mean=float(np.abs(shift).mean()),
            root_shift_max=float(np.abs(shift).max()), contact_fraction=float(contacts.mean()),
        )
        return RetargetResult(clip, report, scaled, contacts, feet, shift, iterations)

    # -- per-frame IK
    def _set_targets(self, tasks: list[_Task], scaled: ScaledHuman, feet: FootPlan, k: int,
                     lift: float = 0.0, foot_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point every task at frame ``k``'s targets; returns the position targets, bodies and costs for the error."""
        targets, bodies, costs = [], [], []
        for item in tasks:
            if item.is_foot >= 0:
                w = feet.pin_weight[k, item.is_foot]
                pos = feet.pos[k, item.is_foot]
                if lift and w < 1.0:
                    pos = pos + np.array([0.0, 0.0, (1.0 - w) * lift])
                quat = feet.quat[k, item.is_foot]
                scale = 1.0 + (self.config.pin_cost_scale * foot_scale - 1.0) * w
                item.task.set_position_cost(item.position_cost * scale)
                item.task.set_orientation_cost(item.orientation_cost * scale)
                p_cost = item.position_cost * scale
            else:
                pos = scaled.positions[k, item.key]
                if lift:
                    pos = pos + np.array([0.0, 0.0, lift])
                quat = scaled.quats[k, item.key]
                p_cost = item.position_cost
            item.task.set_target(mink.SE3(np.concatenate((quat, pos))))
            if p_cost > 0:
                targets.append(pos)
                bodies.append(item.body)
                costs.append(p_cost)
        return np.array(targets), np.array(bodies), np.array(costs)

    def _iterate(self, tasks: list[_Task], targets: np.ndarray, bodies: np.ndarray, costs: np.ndarray,
                 max_iterations: int) -> int:
        configuration = self.configuration
        all_tasks = [item.task for item in tasks] + [self.posture]
        if self.temporal is not None and self._previous is not None:
            self.temporal.set_target(self._previous)
            all_tasks.append(self.temporal)
        weights = costs**2 / np.sum(costs**2)

        def error() -> float:
            return float(np.sqrt(np.sum(weights * np.sum((configuration.data.xpos[bodies] - targets) ** 2, axis=-1))))

        previous = error()
        steps = 0
        while steps < max_iterations:
            velocity = mink.solve_ik(configuration, all_tasks, 1.0, self.config.solver, damping=self.config.damping,
                                     limits=self.limits)
            configuration.integrate_inplace(velocity, 1.0)
            steps += 1
            current = error()
            if previous - current < self.config.tolerance:
                break
            previous = current
        return steps

    def _solve(self, scaled: ScaledHuman, feet: FootPlan, tasks: list[_Task]) -> tuple[np.ndarray, np.ndarray]:
        t = scaled.num_frames
        qpos = np.empty((t, self.model.nq))
        iterations = np.zeros(t, dtype=int)
        self.configuration.update(self._default_q(scaled.positions[0, 0], scaled.quats[0, 0]))
        for k in range(t):
            targets, bodies, costs = self._set_targets(tasks, scaled, feet, k)
            budget = self.config.max_iterations * (_FIRST_FRAME_ITERATIONS if k == 0 else 1)
            self.step_limit.start(self.configuration.q, active=k > 0)
            self._previous = qpos[k - 1] if k > 0 else None
            iterations[k] = self._iterate(tasks, targets, bodies, costs, budget)
            qpos[k] = self.configuration.q
        self._previous = None
        return qpos, iterations

    # -- ground contact
    def _foot_state(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal position (T, 2, 2) and lowest contact point height (T, 2) of each foot for ``qpos`` (T, nq)."""
        data = mujoco.MjData(self.model)
        xy = np.empty((len(qpos), 2, 2))
        low = np.empty((len(qpos), 2))
        spheres = self.calibration.foot_spheres
        for k, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(self.model, data)
            for f, body in enumerate(self._foot_bodies):
                xy[k, f] = data.xpos[body, :2]
                centres = data.xpos[body] + spheres[f] @ data.xmat[body].reshape(3, 3).T
                low[k, f] = centres[:, 2].min() - self.calibration.foot_radius
        return xy, low

    def _repair(self, qpos: np.ndarray, scaled: ScaledHuman, feet: FootPlan, contacts: np.ndarray,
                shift: np.ndarray, tasks: list[_Task], foot_xy: np.ndarray, low: np.ndarray) -> int:
        """Re-solve, in place, stance frames whose foot strays from its pin (horizontally or off the floor)
        by more than ``repair_tolerance``: the pinned feet held harder, everything else shifted by ``shift``."""
        drift = np.linalg.norm(foot_xy - feet.pos[..., :2], axis=-1)
        stray = contacts & ((drift > self.config.repair_tolerance) | (np.abs(low) > self.config.repair_tolerance))
        bad = np.flatnonzero(stray.any(axis=1))
        for k in bad:
            self.configuration.update(qpos[k])
            self.step_limit.start(qpos[k])
            targets, bodies, costs = self._set_targets(tasks, scaled, feet, k, lift=float(shift[k]),
                                                       foot_scale=_REPAIR_COST_SCALE)
            self._iterate(tasks, targets, bodies, costs, self.config.max_iterations)
            qpos[k] = self.configuration.q
        if len(bad):
            logger.debug("re-solved %d stance frames whose foot strayed from its pin", len(bad))
        return len(bad)


def ground_shift(low: np.ndarray, contacts: np.ndarray, smoothing: float) -> np.ndarray:
    """(T,) root height correction from the lowest foot points ``low`` (T, 2) and the contacts (T, 2).

    In contact frames: minus the lowest point of the stance feet (which puts it on the floor);
    between contacts: linearly interpolated; then Gaussian-smoothed (``smoothing`` frames) and raised
    where needed so that no foot ends below the floor.
    """
    stance = np.where(contacts, low, np.inf).min(axis=1)
    in_contact = np.isfinite(stance)
    frames = np.arange(len(low))
    shift = np.interp(frames, frames[in_contact], -stance[in_contact]) if in_contact.any() else np.zeros(len(low))
    if smoothing > 0 and len(shift) > 1:
        shift = gaussian_filter1d(shift, smoothing, mode="nearest")
    return np.maximum(shift, -low.min(axis=1))


def retarget(motion: Any, config: RetargetConfig | None = None) -> RetargetResult:
    """Retarget one motion with a fresh :class:`Retargeter` (use one instance for many motions)."""
    return Retargeter(config).retarget(motion)


__all__ = [
    "FootPlan", "RetargetResult", "Retargeter", "clean_contacts", "detect_contacts", "ground_shift", "lowest_point",
    "plan_feet", "retarget",
]
