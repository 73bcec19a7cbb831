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
- ``frames_per_second``: output frames over the wall time of the whole retargeting (resampling,
  scaling, IK, ground correction and G1 forward kinematics; computing these metrics is not
  counted), on one core.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

import mujoco
import numpy as np

from generation.retarget import mapping
from generation.retarget.mapping import CORRESPONDENCE, FOOT_KEYS
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.robots.g1 import FOOT_BODIES, G1Indices
from zerowbc_envs.utils.rotations import quat_rotate

END_EFFECTOR_GROUPS: tuple[str, ...] = ("wrists", "feet")
LIMIT_TOLERANCE = 1e-6  # rad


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


def clip_metrics(clip: MotionClip, scaled: Any, contacts: np.ndarray, calibration: mapping.Calibration,
                 model: mujoco.MjModel) -> dict[str, Any]:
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
    return {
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


__all__ = ["clip_metrics", "foot_lowest_points", "foot_skate", "format_markdown", "joint_limit_violations",
           "quality_report", "to_json"]
