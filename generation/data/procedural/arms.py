"""Arm modes: functions of an :class:`ArmContext` giving world wrist targets and elbow poles."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from generation.data.paths import minjerk, planar, unit
from generation.data.procedural.body import _REST, ARM_LENGTH, ELBOW, SIDE, WRIST, BodyStyle


@dataclass
class ArmContext:
    """What arm targets may depend on: the finished body channels and shoulder positions."""

    t: np.ndarray  # (T,) seconds
    channels: dict[str, np.ndarray]
    shoulder: np.ndarray  # (T, 2, 3) world
    swing: np.ndarray  # (T,) -1..1, +1 when the left foot is ahead
    box_center: np.ndarray | None = None  # (T, 3)
    box_heading: np.ndarray | None = None  # (T,) heading-aligned box frame yaw
    grasp_local: np.ndarray | None = None  # (2, 3) grasp points in the heading-aligned box frame


ArmMode = Callable[[ArmContext], tuple[np.ndarray, np.ndarray]]  # -> world wrist targets, world poles


def _arm_rel_to_world(ctx: ArmContext, rel: np.ndarray, pole_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    heading = ctx.channels["heading"][:, None]
    return ctx.shoulder + planar(heading, rel), planar(heading, pole_rel)


def natural_arms(style: BodyStyle) -> ArmMode:
    """Arms hanging relaxed, elbows a little bent, swinging against the legs."""

    def mode(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
        rel = np.zeros((len(ctx.t), 2, 3))
        poles = np.zeros_like(rel)
        for side in range(2):
            swing = -SIDE[side] * style.arm_swing * ctx.swing  # the arm opposite the forward leg comes forward
            reach = ARM_LENGTH[side] * (0.97 - 0.07 * np.clip(swing / max(style.arm_swing, 1e-6), 0, 1))
            lateral = SIDE[side] * 0.05
            fwd = 0.03 + swing
            rel[:, side] = np.stack((fwd, np.full_like(fwd, lateral),
                                     -np.sqrt(np.maximum(reach**2 - fwd**2 - lateral**2, 1e-4))), -1)
            poles[:, side] = (-1.0, SIDE[side] * 0.3, 0.0)
        return _arm_rel_to_world(ctx, rel, poles)

    return mode


def sitting_arms(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
    """Hands resting on the thighs."""
    rel = np.array([[0.30, 0.02, -0.38], [0.30, -0.02, -0.38]])
    poles = np.array([[-1.0, 0.6, -0.2], [-1.0, -0.6, -0.2]])
    return _arm_rel_to_world(ctx, np.broadcast_to(rel, ctx.shoulder.shape), np.broadcast_to(poles, ctx.shoulder.shape))


def box_arms(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
    """Wrists on the box's side faces, elbows out and down."""
    targets = ctx.box_center[:, None] + planar(ctx.box_heading[:, None], np.broadcast_to(ctx.grasp_local,
                                                                                       ctx.shoulder.shape))
    poles = planar(ctx.channels["heading"][:, None], np.array([[-0.7, 0.5, -1.0], [-0.7, -0.5, -1.0]]))
    return targets, poles


def raise_arms(sides: tuple[int, ...], style: str, t_start: float, rise: float, hold: float, lower: float,
               base: ArmMode) -> ArmMode:
    """Raise the arms of ``sides`` forward, sideways or overhead, hold, lower; other arms as ``base``."""
    top = {"forward": np.deg2rad(95.0), "sideways": np.deg2rad(90.0), "overhead": np.deg2rad(165.0)}[style]

    def mode(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
        targets, poles = base(ctx)
        tau = ctx.t - t_start
        alpha = np.deg2rad(12.0) + (top - np.deg2rad(12.0)) * (minjerk(tau / rise) - minjerk((tau - rise - hold) / lower))
        rel_t = np.zeros((len(ctx.t), 2, 3))
        rel_p = np.zeros_like(rel_t)
        for side in sides:
            s = SIDE[side]
            if style == "forward":
                plane, pole = np.array([1.0, 0.12 * s]), np.array([-0.3, s * 1.0, 0.0])
            elif style == "sideways":
                plane, pole = np.array([0.1, s * 1.0]), np.array([-1.0, 0.0, -0.1])
            else:
                plane, pole = np.array([0.45, s * 0.89]), np.array([-0.89, s * 0.45, 0.0])
            plane = plane / np.linalg.norm(plane)
            direction = np.stack((np.sin(alpha) * plane[0], np.sin(alpha) * plane[1], -np.cos(alpha)), -1)
            rel_t[:, side] = 0.96 * ARM_LENGTH[side] * direction
            rel_p[:, side] = pole
        world_t, world_p = _arm_rel_to_world(ctx, rel_t, rel_p)
        for side in sides:
            targets[:, side], poles[:, side] = world_t[:, side], world_p[:, side]
        return targets, poles

    return mode


def wave_arm(side: int, t_start: float, rise: float, waving: float, lower: float, frequency: float,
             base: ArmMode) -> ArmMode:
    """Raise the upper arm out to the side with the forearm up beside the head, swing the forearm side to
    side at ``frequency`` Hz, lower the arm; the other arm as ``base``."""
    s = SIDE[side]
    lengths = (np.linalg.norm(_REST[ELBOW[side]]), np.linalg.norm(_REST[WRIST[side]]))

    def direction(angle: np.ndarray) -> np.ndarray:  # from straight down towards the side, a little forward
        return unit(np.stack((0.15 + 0 * angle, s * np.sin(angle), -np.cos(angle)), -1))

    def mode(ctx: ArmContext) -> tuple[np.ndarray, np.ndarray]:
        targets, poles = base(ctx)
        tau = ctx.t - t_start
        up = minjerk(tau / rise) - minjerk((tau - rise - waving) / lower)
        envelope = minjerk((tau - 0.8 * rise) / 0.3) * minjerk((rise + waving - tau) / 0.3)
        swing = np.deg2rad(25.0) * np.sin(2 * np.pi * frequency * (tau - 0.8 * rise)) * envelope
        upper = np.deg2rad(15.0) + np.deg2rad(65.0) * up  # upper arm elevation from hanging
        bend = np.deg2rad(20.0) + np.deg2rad(80.0) * up + swing  # forearm relative to the upper arm
        rel = lengths[0] * direction(upper) + lengths[1] * direction(upper + bend)
        hinge = np.broadcast_to(np.array([s, 0.0, 0.0]), rel.shape)  # bend in the frontal plane
        pole = np.cross(rel, hinge)  # makes the IK's hinge (pole x target) this axis
        heading = ctx.channels["heading"]
        targets[:, side] = ctx.shoulder[:, side] + planar(heading, rel)
        poles[:, side] = planar(heading, pole)
        return targets, poles

    return mode
