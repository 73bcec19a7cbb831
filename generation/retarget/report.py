"""Retargeting quality: per-clip metrics, their aggregate over a set of motions, and markdown.

Metrics (metres, radians, frames per second), all measured on the *final* clip (G1 forward
kinematics of its joint angles, as the tracking environment replays it):

- ``error``: per body group, mean and max distance between the scaled human target of each body
  (:class:`generation.retarget.ik.ScaledHuman`) and the G1 body origin; ``ee_error_*`` pools
  the end effectors (wrists and feet, the g_inter bodies besides the root).
- ``skate``: per contact phase of a foot (the human's contacts), the largest horizontal distance of
  the G1 foot (ankle_roll origin) from where it was at touchdown; mean and max over phases.
- ``penetration``: how far the lowest foot contact point (the G1's foot spheres) goes below the
  floor, max over frames (and mean over all frames); ``float_contact_mean``: mean height of the
  stance feet's lowest point during contact (0 = resting on the floor).
- ``joint_limit_violations``: joint values outside the model's ranges (count, and the largest excess).
- ``jitter``: per joint group and over all joints (``all``), the RMS second difference of the
  joint angles (rad per frame, normalised to 50 fps): the frame-to-frame chatter an IK that flips
  between solutions produces (natural acceleration counts too, hence the thresholds).
- ``floating_share``: of the frames where a human foot rests (its scaled ankle moves slower than
  ``FOOT_REST_SPEED``), the share where neither G1 foot's lowest point is within
  ``FLOAT_TOLERANCE`` of the floor or of a support (``support_height``).
- ``limit_time``: per joint, the share of frames within ``NEAR_LIMIT`` of a joint limit.

Each of the last three has a threshold (:data:`SUSPECT_THRESHOLDS`); a clip over any of them is
listed as suspect, with the reasons, in ``suspect`` (per clip) and the report's ``suspect_clips``.
- ``frames_per_second``: output frames over the wall time of the whole retargeting (resampling,
  scaling, IK, ground correction and G1 forward kinematics; computing these metrics is not
  counted), on one core.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import mujoco
import numpy as np

from generation.retarget import mapping
from generation.retarget.mapping import CORRESPONDENCE, FOOT_KEYS
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.robots.g1 import FOOT_BODIES, G1Indices
from zerowbc_envs.robots.g1_data import JOINT_NAMES
from zerowbc_envs.utils.rotations import quat_rotate

END_EFFECTOR_GROUPS: tuple[str, ...] = ("wrists", "feet")
LIMIT_TOLERANCE = 1e-6  # rad
JITTER_FPS = 50.0  # jitter is reported per frame at this rate
NEAR_LIMIT = 0.01  # rad
FLOAT_TOLERANCE = 0.02  # m
FOOT_REST_SPEED = 0.15  # m/s: a human ankle slower than this rests on something
# A clip is suspect above any of these. Whole-body jitter: a careful retargeter gets about 0.006 rad
# on a real box lift. Per group the bar is higher, since natural gait alone puts the legs near
# 0.012 (a knee swinging 1 rad at 1 Hz accelerates 0.016 rad per frame at 50 fps); a group above
# it chatters. A joint may sit at its limit for a fifth of a clip; a few floating frames are blends.
SUSPECT_THRESHOLDS: dict[str, float] = {"jitter": 0.01, "jitter_group": 0.02, "limit_time": 0.2,
                                        "floating_share": 0.05}
JOINT_GROUPS: dict[str, tuple[str, ...]] = {
    "legs": tuple(n for n in JOINT_NAMES if any(k in n for k in ("hip", "knee", "ankle"))),
    "waist": tuple(n for n in JOINT_NAMES if n.startswith("waist")),
    "arms": tuple(n for n in JOINT_NAMES if any(k in n for k in ("shoulder", "elbow"))),
    "wrists": tuple(n for n in JOINT_NAMES if "wrist" in n),
}


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    padded = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def foot_lowest_points(clip: MotionClip, calibration: mapping.Calibration) -> np.ndarray:
    """(T, 2) height of the lowest contact point of each foot along ``clip``."""
    out = np.empty((clip.num_frames, 2))
    for f, body in enumerate(FOOT_BODIES):
        b = clip.body_index(body)
        spheres = calibration.foot_spheres[f]
        quat = np.broadcast_to(clip.body_quat_w[:, b, None, :], (clip.num_frames, len(spheres), 4))
        centres = quat_rotate(quat, np.broadcast_to(spheres, (clip.num_frames, *spheres.shape)))
        out[:, f] = clip.body_pos_w[:, b, 2] + centres[..., 2].min(axis=-1) - calibration.foot_radius
    return out


def foot_skate(clip: MotionClip, contacts: np.ndarray) -> list[float]:
    """Per contact phase (both feet): the largest horizontal drift of the foot from its touchdown position."""
    out = []
    for f, body in enumerate(FOOT_BODIES):
        xy = clip.body_pos_w[:, clip.body_index(body), :2]
        for a, b in _runs(contacts[:, f]):
            out.append(float(np.linalg.norm(xy[a:b + 1] - xy[a], axis=-1).max()))
    return out


def joint_limit_violations(clip: MotionClip, model: mujoco.MjModel) -> tuple[int, float]:
    """Number of (frame, joint) values outside the model's ranges and the largest excess (rad)."""
    lo, hi = model.jnt_range[G1Indices.from_model(model).joint_ids].T
    excess = np.maximum(lo - clip.joint_pos, clip.joint_pos - hi)
    return int(np.sum(excess > LIMIT_TOLERANCE)), float(max(excess.max(), 0.0))


def joint_jitter(clip: MotionClip) -> dict[str, float]:
    """Per joint group (and ``all``): RMS second difference of the joint angles, rad per frame at 50 fps."""
    d2 = np.diff(clip.joint_pos, n=2, axis=0) * (clip.fps / JITTER_FPS) ** 2  # a second difference scales as dt^2
    if len(d2) == 0:
        return {group: 0.0 for group in (*JOINT_GROUPS, "all")}
    out = {group: float(np.sqrt(np.mean(d2[:, [JOINT_NAMES.index(n) for n in names]] ** 2)))
           for group, names in JOINT_GROUPS.items()}
    out["all"] = float(np.sqrt(np.mean(d2**2)))
    return out


def limit_time(clip: MotionClip, model: mujoco.MjModel) -> dict[str, float]:
    """Per joint: the share of frames within :data:`NEAR_LIMIT` of either limit."""
    lo, hi = model.jnt_range[G1Indices.from_model(model).joint_ids].T
    near = (clip.joint_pos - lo < NEAR_LIMIT) | (hi - clip.joint_pos < NEAR_LIMIT)
    return {name: float(share) for name, share in zip(JOINT_NAMES, near.mean(axis=0), strict=True)}


def floating_frames(clip: MotionClip, scaled: Any, calibration: mapping.Calibration,
                    support_height: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(resting, floating) (T,) bool: a human foot rests / and yet no G1 foot is on the floor or a support.

    ``support_height(xy (N, 2)) -> (N,)`` is the height of the scene's support under each point
    (default: the floor, 0); a G1 foot is supported when its lowest point is within
    :data:`FLOAT_TOLERANCE` of it.
    """
    ankles = scaled.positions[:, [mapping.KEYS.index(k) for k in FOOT_KEYS]]
    speed = np.linalg.norm(np.gradient(ankles, 1.0 / scaled.fps, axis=0), axis=-1)
    resting = (speed < FOOT_REST_SPEED).any(axis=1)
    low = foot_lowest_points(clip, calibration)
    feet_xy = np.stack([clip.body_pos_w[:, clip.body_index(b), :2] for b in FOOT_BODIES], axis=1)
    ground = np.zeros(low.shape) if support_height is None else support_height(feet_xy.reshape(-1, 2)).reshape(low.shape)
    supported = (np.abs(low - ground) < FLOAT_TOLERANCE).any(axis=1)
    return resting, resting & ~supported


def suspect_reasons(jitter: Mapping[str, float], limits: Mapping[str, float], floating_share: float) -> list[str]:
    """Why a clip is suspect (empty when it is not), against :data:`SUSPECT_THRESHOLDS`."""
    reasons = []
    if jitter["all"] > SUSPECT_THRESHOLDS["jitter"]:
        reasons.append(f"jitter {jitter['all']:.4f} rad over all joints")
    rough = {g: v for g, v in jitter.items() if g != "all" and v > SUSPECT_THRESHOLDS["jitter_group"]}
    if rough:
        reasons.append("jitter " + ", ".join(f"{g} {v:.4f} rad" for g, v in rough.items()))
    pinned = {j: v for j, v in limits.items() if v > SUSPECT_THRESHOLDS["limit_time"]}
    if pinned:
        reasons.append("at a joint limit " + ", ".join(f"{j.removesuffix('_joint')} {100 * v:.0f} %"
                                                       for j, v in pinned.items()))
    if floating_share > SUSPECT_THRESHOLDS["floating_share"]:
        reasons.append(f"floating in {100 * floating_share:.0f} % of the human's resting frames")
    return reasons


def clip_metrics(clip: MotionClip, scaled: Any, contacts: np.ndarray, calibration: mapping.Calibration,
                 model: mujoco.MjModel, support_height: Callable[[np.ndarray], np.ndarray] | None = None
                 ) -> dict[str, Any]:
    """The metrics of one retargeted clip (``scaled``: its :class:`ScaledHuman` targets)."""
    errors: dict[str, list[np.ndarray]] = {}
    for i, c in enumerate(CORRESPONDENCE):
        if c.position_body is None:
            continue
        distance = np.linalg.norm(clip.body_pos_w[:, clip.body_index(c.position_body)] - scaled.positions[:, i], axis=-1)
        errors.setdefault(c.group, []).append(distance)
    by_group = {group: np.concatenate(values) for group, values in errors.items()}
    end_effectors = np.concatenate([by_group[g] for g in END_EFFECTOR_GROUPS])
    low = foot_lowest_points(clip, calibration)
    skates = foot_skate(clip, contacts)
    violations, excess = joint_limit_violations(clip, model)
    stance = low[contacts]
    jitter = joint_jitter(clip)
    limits = limit_time(clip, model)
    resting, floating = floating_frames(clip, scaled, calibration, support_height)
    floating_share = float(floating.sum() / max(resting.sum(), 1))
    return {
        "jitter": jitter, "limit_time": limits, "limit_time_max": max(limits.values()),
        "floating_frames": int(floating.sum()), "floating_share": floating_share,
        "suspect": suspect_reasons(jitter, limits, floating_share),
        "error": {group: {"mean": float(v.mean()), "max": float(v.max()), "count": int(v.size)}
                  for group, v in by_group.items()},
        "ee_error_mean": float(end_effectors.mean()), "ee_error_max": float(end_effectors.max()),
        "ee_error_count": int(end_effectors.size),
        "skate_per_phase": skates,
        "skate_mean": float(np.mean(skates)) if skates else 0.0,
        "skate_max": float(np.max(skates)) if skates else 0.0,
        "penetration_max": float(max(-low.min(), 0.0)),
        "penetration_mean": float(np.maximum(-low, 0.0).mean()),
        "float_contact_mean": float(stance.mean()) if stance.size else 0.0,
        "contact_frames": [int(contacts[:, f].sum()) for f in range(len(FOOT_KEYS))],
        "joint_limit_violations": violations, "joint_limit_excess_max": excess,
    }


def _report_of(item: Any) -> Mapping[str, Any]:
    return item.report if hasattr(item, "report") else item


def quality_report(results: Iterable[Any]) -> dict[str, Any]:
    """Aggregate the reports of many retargetings (RetargetResult objects or their ``report`` dicts).

    Means are over all frames (or all contact phases for skating) of all clips, maxima over all of
    them; ``frames_per_second`` is total frames over total retargeting time.
    """
    reports = [_report_of(r) for r in results]
    if not reports:
        return {"clips": 0, "frames": 0}
    frames = sum(r["frames"] for r in reports)
    seconds = sum(r["seconds"] for r in reports)
    groups: dict[str, dict[str, float]] = {}
    for group in sorted({g for r in reports for g in r["error"]}):
        parts = [r["error"][group] for r in reports if group in r["error"]]
        count = sum(p["count"] for p in parts)
        groups[group] = {"mean": sum(p["mean"] * p["count"] for p in parts) / count,
                         "max": max(p["max"] for p in parts)}
    ee_count = sum(r["ee_error_count"] for r in reports)
    skates = [s for r in reports for s in r["skate_per_phase"]]
    by_input: dict[str, dict[str, float]] = {}
    for kind in sorted({r.get("input", "") for r in reports}):
        sub = [r for r in reports if r.get("input", "") == kind]
        by_input[kind] = {"clips": len(sub), "frames": sum(r["frames"] for r in sub),
                          "frames_per_second": sum(r["frames"] for r in sub) / max(sum(r["seconds"] for r in sub), 1e-12)}
    return {
        "clips": len(reports), "frames": frames, "seconds": seconds,
        "frames_per_second": frames / max(seconds, 1e-12), "by_input": by_input,
        "ee_error_mean": sum(r["ee_error_mean"] * r["ee_error_count"] for r in reports) / ee_count,
        "ee_error_max": max(r["ee_error_max"] for r in reports),
        "error": groups,
        "skate_mean": float(np.mean(skates)) if skates else 0.0,
        "skate_max": float(np.max(skates)) if skates else 0.0,
        "contact_phases": len(skates),
        "penetration_max": max(r["penetration_max"] for r in reports),
        "penetration_mean": sum(r["penetration_mean"] * r["frames"] for r in reports) / frames,
        "float_contact_mean": sum(r["float_contact_mean"] * r["frames"] for r in reports) / frames,
        "joint_limit_violations": sum(r["joint_limit_violations"] for r in reports),
        "joint_limit_excess_max": max(r["joint_limit_excess_max"] for r in reports),
        "repaired_frames": sum(r.get("repaired_frames", 0) for r in reports),
        "jitter_max": {g: max(r["jitter"][g] for r in reports) for g in reports[0]["jitter"]},
        "limit_time_max": max(r["limit_time_max"] for r in reports),
        "floating_share_max": max(r["floating_share"] for r in reports),
        "thresholds": dict(SUSPECT_THRESHOLDS),
        "suspect_clips": {str(r.get("name", i)): r["suspect"] for i, r in enumerate(reports) if r["suspect"]},
    }


def _cm(value: float) -> str:
    return f"{100.0 * value:.2f} cm"


def format_markdown(quality: Mapping[str, Any], title: str = "Retargeting quality",
                    failures: Mapping[str, str] | None = None) -> str:
    """The aggregate of :func:`quality_report` as a markdown document (plus skipped inputs, if any)."""
    lines = [f"# {title}", ""]
    if not quality.get("clips"):
        lines += ["No motion was retargeted.", ""]
    else:
        lines += [
            f"{quality['clips']} clips, {quality['frames']} frames, {quality['seconds']:.2f} s: "
            f"**{quality['frames_per_second']:.0f} frames/s** on one core.", "",
            "| metric | mean | max |", "|---|---|---|",
            f"| end-effector error (wrists, feet) | {_cm(quality['ee_error_mean'])} | {_cm(quality['ee_error_max'])} |",
            f"| foot skate per contact phase ({quality['contact_phases']} phases) | {_cm(quality['skate_mean'])} "
            f"| {_cm(quality['skate_max'])} |",
            f"| ground penetration | {_cm(quality['penetration_mean'])} | {_cm(quality['penetration_max'])} |",
            f"| stance foot height (lowest point) | {_cm(quality['float_contact_mean'])} | |",
            f"| joint-limit violations | {quality['joint_limit_violations']} values "
            f"| {quality['joint_limit_excess_max']:.2e} rad |",
            "", "| body group | mean error | max error |", "|---|---|---|",
        ]
        lines += [f"| {group} | {_cm(v['mean'])} | {_cm(v['max'])} |" for group, v in quality["error"].items()]
        limits = quality["thresholds"]
        lines += ["", "| smoothness and support (worst clip) | value | suspect above |", "|---|---|---|"]
        lines += [f"| jitter, {group} (rad/frame at 50 fps) | {v:.4f} | "
                  f"{limits['jitter'] if group == 'all' else limits['jitter_group']} |"
                  for group, v in quality["jitter_max"].items()]
        lines += [f"| time within {NEAR_LIMIT} rad of a joint limit (worst joint) | "
                  f"{100 * quality['limit_time_max']:.0f} % | {100 * limits['limit_time']:.0f} % |",
                  f"| floating while the human's foot rests | {100 * quality['floating_share_max']:.0f} % "
                  f"| {100 * limits['floating_share']:.0f} % |"]
        suspects = quality["suspect_clips"]
        lines += ["", f"**Suspect clips: {len(suspects)}**" + ("" if suspects else " (none over a threshold)"), ""]
        if suspects:
            lines += ["| clip | why |", "|---|---|"]
            lines += [f"| {name} | {'; '.join(reasons).replace('|', '/')} |" for name, reasons in suspects.items()]
        if quality.get("by_input"):
            lines += ["", "| input | clips | frames | frames/s |", "|---|---|---|---|"]
            lines += [f"| {kind} | {v['clips']} | {v['frames']} | {v['frames_per_second']:.0f} |"
                      for kind, v in quality["by_input"].items()]
        lines.append("")
    if failures:
        lines += [f"## Skipped inputs ({len(failures)})", "", "| input | reason |", "|---|---|"]
        lines += [f"| {name} | {reason.replace('|', '/')} |" for name, reason in failures.items()]
        lines.append("")
    return "\n".join(lines)


def to_json(quality: Mapping[str, Any], **extra: Any) -> str:
    """``quality`` (and ``extra`` keys) as indented JSON."""
    return json.dumps({**quality, **extra}, indent=2, sort_keys=True)


__all__ = ["SUSPECT_THRESHOLDS", "clip_metrics", "floating_frames", "foot_lowest_points", "foot_skate",
           "format_markdown", "joint_jitter", "joint_limit_violations", "limit_time", "quality_report",
           "suspect_reasons", "to_json"]
