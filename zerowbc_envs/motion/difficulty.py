"""Motion difficulty grading: a 1–10 rating of a clip from its kinematics, after the paper's table.

The paper's appendix ("Motion Difficulty Grading System"):

======  =================================  ===================================================
rating  representative actions             interpretation
======  =================================  ===================================================
1       stand, raise arms, wave hands      mostly static or upper-body, low intensity
2–4     walk, step, turn                   basic locomotion, stable rhythm
5–7     walk, run, jump, walk backwards    locomotion combined with dynamic actions
8       crawl, kneel, crawl on knees       low-posture ground movements
9–10    cartwheel, backflip, jump, dance   high-skill or acrobatic
======  =================================  ===================================================

:func:`grade_clip` measures features (:class:`DifficultyGrade.features`) and
maps them onto that table; each band a clip enters adds a rating and a reason,
and the rating is the highest band entered:

- **1** static or upper-body only (the default).
- **2–4** locomotion: walking speed (2 below 0.6 m/s, 3 below 1.2, 4 above),
  turning (yaw rate: 2 below 1 rad/s, 3 below 2, 4 above), stepping in place
  (2), and +1 (at most 4) for walking while turning. Whole-body posture changes
  without locomotion (a squat's pelvis travel, bending the pelvis forward) are 2.
- **5–7** dynamic: running (speed from 1.8 m/s, or walking speed with flight
  phases), jumping (an airborne phase of 0.15 s or more), walking backwards;
  stronger versions rate higher and a combination of two adds 1 (at most 7).
- **8** low posture: pelvis below 0.55 of the G1's standing height while a
  knee, a hand or the pelvis is on the floor (kneeling, crawling, lying).
- **9–10** acrobatic: the pelvis inverted (tilt above 120°) or rotating more
  than 90° while airborne; both together are 10.

Heights are measured from the clip's floor: the level of the lower ankle in
stance (2nd percentile over frames) minus the G1's ankle height. A foot is
lifted when its ankle is above that stance level; the clip is airborne when
both feet are lifted by ``airborne_height`` and nothing else touches the floor.

The table puts standing, raising arms and waving all at 1, so ratings tie
often. :attr:`DifficultyGrade.intensity` is a finer, continuous score used only
to order clips within a rating (ties are broken by ``(rating, intensity)``, see
:attr:`DifficultyGrade.sort_key`): mean joint speed (rad/s) + mean horizontal
root speed (m/s) + 0.5 · mean yaw rate (rad/s) + mean vertical pelvis speed
(m/s). Standing scores near 0, an arm raise above it, walking above both.

A rating stored in the clip (``clip.difficulty`` 1–10) wins over the grader:
:func:`rating_for`. List a folder with ``python -m zerowbc_envs.motion.difficulty FOLDER``.

Not detected: dance (the table's 9–10 "dance" has no simple kinematic
signature here beyond its jumps and turns, which rate it 5–7).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.robots.g1 import FOOT_BODIES, ROOT_BODY
from zerowbc_envs.robots.g1_data import DEFAULT_ROOT_HEIGHT, JOINT_NAMES
from zerowbc_envs.utils.rotations import angular_velocity_from_quats, quat_to_matrix, yaw_of

MIN_RATING = 1
MAX_RATING = 10
LABEL = "label"
GRADER = "grader"

# Bodies other than the feet that may carry weight on the floor (kneeling, crawling, lying).
SUPPORT_BODIES: tuple[str, ...] = (
    ROOT_BODY, "left_knee_link", "right_knee_link", "left_wrist_yaw_link", "right_wrist_yaw_link",
)
ARM_JOINT_INDEX = np.array(
    [i for i, name in enumerate(JOINT_NAMES) if any(part in name for part in ("shoulder", "elbow", "wrist"))]
)


@dataclass(frozen=True)
class GraderConfig:
    """Thresholds of the grader (SI units; times in seconds).

    Attributes:
        nominal_pelvis_height: G1 pelvis height above the floor when standing (m).
        ankle_height: ankle-roll frame above the sole (m), to find the floor from the feet.
        travel_window: window of the travel speed, horizontal root displacement / window (s).
        walk_speed: travel speed (80th percentile) that counts as walking (m/s).
        walk_speeds: band edges for ratings 2 | 3 | 4 of walking speed (m/s).
        run_speed: speed (80th percentile) that counts as running (m/s).
        run_speeds: band edges for ratings 5 | 6 | 7 of running speed (m/s).
        turn_total: total absolute heading change that counts as turning (rad).
        turn_rate: 90th-percentile yaw rate that counts as turning (rad/s).
        turn_rates: band edges for ratings 2 | 3 | 4 of yaw rate (rad/s).
        step_height: ankle lift that counts as a step (m).
        min_step: shortest lift that counts as a step.
        squat_range: pelvis height travel (2nd to 98th percentile) that counts as a posture change (m).
        bend_tilt: pelvis tilt that counts as bending (rad).
        airborne_height: ankle lift of both feet for an airborne frame (m).
        support_height: a support body this close to the floor touches it (m).
        min_airborne: shortest airborne phase counted (s).
        jump_airborne: airborne phases from these lengths rate 5 | 6 | 7 as jumps (s).
        backward_fraction: share of moving frames going backwards for walking backwards.
        backward_speed: speed for walking backwards (m/s).
        backward_fast_speed: walking backwards at this speed rates 6 (m/s).
        low_posture_ratio: pelvis height below this fraction of nominal is low.
        min_low_posture: shortest low posture with floor support counted (s).
        inverted_tilt: pelvis tilt above this counts as inverted (rad).
        min_inverted: shortest inversion counted (s).
        aerial_rotation: rotation during one airborne phase that counts as a flip or spin (rad).
        arm_range: arm joint travel reported as upper-body motion (rad).
    """

    nominal_pelvis_height: float = DEFAULT_ROOT_HEIGHT
    ankle_height: float = 0.035
    travel_window: float = 1.0
    walk_speed: float = 0.15
    walk_speeds: tuple[float, float] = (0.6, 1.2)
    run_speed: float = 1.8
    run_speeds: tuple[float, float] = (2.5, 3.5)
    turn_total: float = math.pi / 3
    turn_rate: float = 0.5
    turn_rates: tuple[float, float] = (1.0, 2.0)
    step_height: float = 0.03
    min_step: float = 0.1
    squat_range: float = 0.08
    bend_tilt: float = math.radians(45.0)
    airborne_height: float = 0.08
    support_height: float = 0.12
    min_airborne: float = 0.06
    jump_airborne: tuple[float, float, float] = (0.15, 0.3, 0.45)
    backward_fraction: float = 0.5
    backward_speed: float = 0.3
    backward_fast_speed: float = 1.0
    low_posture_ratio: float = 0.55
    min_low_posture: float = 0.5
    inverted_tilt: float = math.radians(120.0)
    min_inverted: float = 0.1
    aerial_rotation: float = math.pi / 2
    arm_range: float = 0.3

    def __post_init__(self) -> None:
        for key in ("nominal_pelvis_height", "travel_window", "walk_speed", "run_speed", "step_height", "airborne_height",
                    "support_height", "backward_speed", "inverted_tilt", "aerial_rotation"):
            if not getattr(self, key) > 0.0:
                raise ValueError(f"{key} must be > 0, got {getattr(self, key)}")
        for key in ("walk_speeds", "run_speeds", "turn_rates", "jump_airborne"):
            edges = getattr(self, key)
            if list(edges) != sorted(edges):
                raise ValueError(f"{key} must be increasing, got {edges}")
        if not self.walk_speed < self.run_speed:
            raise ValueError(f"walk_speed {self.walk_speed} must be below run_speed {self.run_speed}")
        if not 0.0 < self.low_posture_ratio < 1.0 or not 0.0 < self.backward_fraction <= 1.0:
            raise ValueError("low_posture_ratio must be in (0, 1) and backward_fraction in (0, 1]")


@dataclass(frozen=True)
class DifficultyGrade:
    """A clip's rating, the reasons for it and the features measured.

    ``intensity`` orders clips of the same rating; sort by :attr:`sort_key`.
    """

    rating: int
    reasons: list[str]
    features: dict[str, float]
    intensity: float
    category: str = "static"
    source: str = GRADER
    details: dict[str, int] = field(default_factory=dict)  # rating of every band entered

    @property
    def sort_key(self) -> tuple[int, float]:
        return (self.rating, self.intensity)


# ---------------------------------------------------------------------- helpers
def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start indices and lengths of the runs of True in a 1-D bool array."""
    padded = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    starts, ends = edges[::2], edges[1::2]
    return starts, ends - starts


def _band(value: float, edges: Sequence[float], first: int) -> int:
    """``first`` below edges[0], ``first + 1`` below edges[1], …"""
    return first + int(np.searchsorted(np.asarray(edges), value, side="right"))


def _body_z(clip: MotionClip, names: Sequence[str]) -> np.ndarray | None:
    """(T, len(found)) heights of the named bodies the clip has, or None when it has none."""
    found = [clip.body_names.index(n) for n in names if n in clip.body_names]
    return clip.body_pos_w[:, found, 2] if found else None


def clip_features(clip: MotionClip, config: GraderConfig | None = None) -> dict[str, float]:
    """Kinematic features of a clip (see the module docstring); all floats, SI units."""
    cfg = config or GraderConfig()
    dt = 1.0 / clip.fps
    root = clip.root_pos
    vel = np.gradient(root, dt, axis=0)
    speed = np.linalg.norm(vel[:, :2], axis=-1)
    yaw = np.unwrap(yaw_of(clip.root_quat))
    yaw_rate = np.abs(np.gradient(yaw, dt))
    # Travel speed over a window: the pelvis's weight-shift sway while stepping in place cancels out.
    window = int(np.clip(round(cfg.travel_window * clip.fps), 1, clip.num_frames - 1))
    displacement = root[window:, :2] - root[:-window, :2]
    travel = np.linalg.norm(displacement, axis=-1) / (window * dt)
    mid_yaw = yaw[window // 2: window // 2 + len(displacement)]
    forward = np.sum(displacement * np.stack((np.cos(mid_yaw), np.sin(mid_yaw)), axis=-1), axis=-1)
    moving = travel > cfg.walk_speed
    tilt = np.arccos(np.clip(quat_to_matrix(clip.root_quat)[:, 2, 2], -1.0, 1.0))
    ang_speed = np.linalg.norm(angular_velocity_from_quats(clip.root_quat, dt), axis=-1)
    joint_speed = np.abs(np.gradient(clip.joint_pos, dt, axis=0))

    feet_z = _body_z(clip, FOOT_BODIES)
    has_feet = feet_z is not None and feet_z.shape[1] == len(FOOT_BODIES)
    if has_feet:
        stance = float(np.percentile(feet_z.min(axis=1), 2.0))
        floor = stance - cfg.ankle_height
        lift = feet_z - stance  # (T, 2)
    else:
        floor = 0.0
        lift = np.zeros((clip.num_frames, len(FOOT_BODIES)))
    pelvis_height = root[:, 2] - floor
    support_z = _body_z(clip, SUPPORT_BODIES)
    support = (support_z.min(axis=1) - floor < cfg.support_height) if support_z is not None else np.zeros(len(root), bool)

    # Steps: lifts of each foot lasting at least min_step.
    min_step_frames = max(1, round(cfg.min_step * clip.fps))
    step_counts = [int(np.sum(_runs(lift[:, k] > cfg.step_height)[1] >= min_step_frames)) for k in range(lift.shape[1])]
    # Airborne: both feet lifted and no other body on the floor.
    airborne = has_feet & np.all(lift > cfg.airborne_height, axis=1) & ~support
    starts, lengths = _runs(airborne)
    keep = lengths >= max(1, round(cfg.min_airborne * clip.fps))
    starts, lengths = starts[keep], lengths[keep]
    aerial_rotation = max((float(ang_speed[s:s + n].sum() * dt) for s, n in zip(starts, lengths, strict=True)), default=0.0)
    low = (pelvis_height < cfg.low_posture_ratio * cfg.nominal_pelvis_height) & support
    inverted = tilt > cfg.inverted_tilt
    n_moving = int(moving.sum())

    return {
        "duration": float(clip.duration),
        "travel_speed_p80": float(np.percentile(travel, 80.0)),
        "root_speed_mean": float(speed.mean()),
        "path_length": float(speed.sum() * dt),
        "backward_fraction": float(np.sum(moving & (forward < 0.0)) / n_moving) if n_moving else 0.0,
        "yaw_rate_p90": float(np.percentile(yaw_rate, 90.0)),
        "yaw_rate_mean": float(yaw_rate.mean()),
        "total_turn": float(yaw_rate.sum() * dt),
        "pelvis_height_range": float(np.percentile(root[:, 2], 98.0) - np.percentile(root[:, 2], 2.0)),
        "vertical_speed_mean": float(np.abs(vel[:, 2]).mean()),
        "vertical_speed_p98": float(np.percentile(np.abs(vel[:, 2]), 98.0)),
        "pelvis_height_min_ratio": float(np.percentile(pelvis_height, 2.0) / cfg.nominal_pelvis_height),
        "low_posture_time": float(low.sum() * dt),
        "steps": float(sum(step_counts)),
        "feet_stepping": float(sum(c > 0 for c in step_counts)),
        "foot_lift_max": float(lift.max()),
        "airborne_phases": float(len(lengths)),
        "airborne_longest": float(lengths.max() * dt) if len(lengths) else 0.0,
        "airborne_time": float(lengths.sum() * dt),
        "aerial_rotation": aerial_rotation,
        "tilt_max": float(tilt.max()),
        "inverted_time": float(max(_runs(inverted)[1], default=0) * dt),
        "arm_joint_range": float(np.max(np.ptp(clip.joint_pos[:, ARM_JOINT_INDEX], axis=0))),
        "joint_speed_mean": float(joint_speed.mean()),
        "has_feet": float(has_feet),
    }


def intensity_score(features: dict[str, float]) -> float:
    """Mean joint speed + mean root speed + 0.5 · mean yaw rate + mean vertical speed (mixed units, ordering only)."""
    return (features["joint_speed_mean"] + features["root_speed_mean"]
            + 0.5 * features["yaw_rate_mean"] + features["vertical_speed_mean"])


def _bands(f: dict[str, float], cfg: GraderConfig) -> list[tuple[int, str, str]]:
    """Every band the features enter: (rating, category, reason)."""
    bands: list[tuple[int, str, str]] = []
    deg = math.degrees

    # 9–10 acrobatic.
    inverted = f["inverted_time"] >= cfg.min_inverted
    flipping = f["aerial_rotation"] > cfg.aerial_rotation
    if inverted or flipping:
        parts = []
        if inverted:
            parts.append(f"pelvis inverted (tilt up to {deg(f['tilt_max']):.0f} deg for {f['inverted_time']:.2f} s)")
        if flipping:
            parts.append(f"rotates {deg(f['aerial_rotation']):.0f} deg while airborne")
        bands.append((10 if inverted and flipping else 9, "acrobatic", "acrobatic: " + " and ".join(parts)))

    # 8 low posture.
    if f["low_posture_time"] >= cfg.min_low_posture:
        bands.append((8, "low_posture", f"low posture on the floor (kneel/crawl): pelvis down to "
                      f"{f['pelvis_height_min_ratio']:.2f} of standing height for {f['low_posture_time']:.1f} s"))

    # 5–7 dynamic.
    dynamic: list[tuple[int, str]] = []
    speed = f["travel_speed_p80"]
    if speed >= cfg.run_speed:
        dynamic.append((_band(speed, cfg.run_speeds, 5), f"run: travel speed {speed:.2f} m/s (80th pct.)"))
    elif speed >= cfg.walk_speed and f["airborne_phases"] >= 2:
        dynamic.append((5, f"run: {f['airborne_phases']:.0f} flight phases at {speed:.2f} m/s"))
    if f["airborne_longest"] >= cfg.jump_airborne[0]:
        rating = min(7, _band(f["airborne_longest"], cfg.jump_airborne[1:], 5))
        dynamic.append((rating, f"jump: airborne {f['airborne_longest']:.2f} s"))
    if f["backward_fraction"] >= cfg.backward_fraction and speed >= cfg.backward_speed:
        rating = 6 if speed >= cfg.backward_fast_speed else 5
        dynamic.append((rating, f"walks backwards {100 * f['backward_fraction']:.0f}% of the time at {speed:.2f} m/s"))
    if dynamic:
        rating = min(7, max(r for r, _ in dynamic) + (1 if len(dynamic) >= 2 else 0))
        bands.append((rating, "dynamic", "; ".join(reason for _, reason in dynamic)))

    # 2–4 locomotion.
    loco: list[tuple[int, str]] = []
    walking = speed >= cfg.walk_speed
    turning = f["total_turn"] >= cfg.turn_total or f["yaw_rate_p90"] >= cfg.turn_rate
    if walking:
        loco.append((min(4, _band(speed, cfg.walk_speeds, 2)), f"walk: travel speed {speed:.2f} m/s (80th pct.)"))
    if turning:
        loco.append((_band(f["yaw_rate_p90"], cfg.turn_rates, 2),
                     f"turn: {deg(f['total_turn']):.0f} deg in total, yaw rate {f['yaw_rate_p90']:.2f} rad/s (90th pct.)"))
    if not walking and f["feet_stepping"] >= 2 and f["steps"] >= 2 and f["airborne_phases"] == 0:
        loco.append((2, f"steps in place: {f['steps']:.0f} foot lifts up to {f['foot_lift_max']:.2f} m"))
    if loco:
        rating = min(4, max(r for r, _ in loco) + (1 if walking and turning else 0))
        bands.append((rating, "locomotion", "; ".join(reason for _, reason in loco)))
    if f["pelvis_height_range"] >= cfg.squat_range:
        bands.append((2, "posture", f"whole-body posture change (squat/crouch): pelvis travels "
                      f"{f['pelvis_height_range']:.2f} m vertically"))
    if f["tilt_max"] >= cfg.bend_tilt and not inverted:
        bands.append((2, "posture", f"bends: pelvis tilts up to {deg(f['tilt_max']):.0f} deg"))

    # 1 static / upper body.
    if f["arm_joint_range"] >= cfg.arm_range:
        bands.append((1, "upper_body", f"upper-body motion: arm joints travel up to {f['arm_joint_range']:.2f} rad"))
    if not bands:
        bands.append((1, "static", f"static: travel speed {speed:.2f} m/s, no steps, arm travel "
                      f"{f['arm_joint_range']:.2f} rad"))
    return bands


def grade_clip(clip: MotionClip, config: GraderConfig | None = None) -> DifficultyGrade:
    """Rate a clip 1–10 from its kinematics, with the reasons (highest band first)."""
    cfg = config or GraderConfig()
    features = clip_features(clip, cfg)
    bands = sorted(_bands(features, cfg), key=lambda b: -b[0])
    reasons = [reason for _, _, reason in bands]
    if not features["has_feet"]:
        reasons.append("clip has no foot bodies: step and airborne features skipped")
    details: dict[str, int] = {}
    for rating, category, _ in bands:
        details[category] = max(rating, details.get(category, 0))
    rating, category, _ = bands[0]
    return DifficultyGrade(rating=int(rating), reasons=reasons, features=features,
                           intensity=intensity_score(features), category=category, details=details)


def has_label(clip: MotionClip) -> bool:
    return MIN_RATING <= clip.difficulty <= MAX_RATING


def rating_for(clip: MotionClip, config: GraderConfig | None = None) -> int:
    """The clip's own rating when it has one (1–10), else the grader's."""
    return int(clip.difficulty) if has_label(clip) else grade_clip(clip, config).rating


# ---------------------------------------------------------------------- command line
def _loader() -> tuple[Callable[[Path], MotionClip], tuple[str, ...]]:
    try:
        from zerowbc_envs.motion import formats
    except ModuleNotFoundError as error:
        if error.name != "zerowbc_envs.motion.formats":
            raise
        return MotionClip.load, (".npz",)
    return formats.load_motion, tuple(getattr(formats, "SUPPORTED_SUFFIXES", (".npz",)))


def grade_folder(folder: str | Path, recursive: bool = False) -> list[dict[str, object]]:
    """One row per motion file: name, rating, source ('label'/'grader'), intensity, reasons (or error)."""
    load, suffixes = _loader()
    folder = Path(folder)
    pattern = "**/*" if recursive else "*"
    rows: list[dict[str, object]] = []
    for path in sorted(p for p in folder.glob(pattern) if p.is_file() and p.suffix.lower() in suffixes):
        name = str(path.relative_to(folder))
        try:
            clip = load(path)
        except Exception as error:  # noqa: BLE001 - one bad file must not hide the others
            rows.append({"name": name, "rating": None, "source": "error", "intensity": None, "reasons": [str(error)]})
            continue
        grade = grade_clip(clip)
        if has_label(clip):
            reasons = [f"labelled {clip.difficulty} in the file (grader: {grade.rating})"] + grade.reasons
            rows.append({"name": name, "rating": clip.difficulty, "source": LABEL, "intensity": grade.intensity,
                         "reasons": reasons})
        else:
            rows.append({"name": name, "rating": grade.rating, "source": GRADER, "intensity": grade.intensity,
                         "reasons": grade.reasons})
    return rows


def format_table(rows: list[dict[str, object]]) -> str:
    """A markdown table of :func:`grade_folder` rows."""
    lines = ["| name | rating | source | intensity | reasons |", "|---|---|---|---|---|"]
    for row in rows:
        rating = "-" if row["rating"] is None else str(row["rating"])
        intensity = "-" if row["intensity"] is None else f"{row['intensity']:.3f}"
        reasons = "; ".join(str(r) for r in row["reasons"]).replace("|", "/")
        lines.append(f"| {row['name']} | {rating} | {row['source']} | {intensity} | {reasons} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m zerowbc_envs.motion.difficulty",
        description="Rate every motion file in a folder 1-10 (a rating stored in the file wins over the grader).",
    )
    parser.add_argument("folder", type=Path)
    parser.add_argument("--recursive", "-r", action="store_true", help="descend into sub-folders")
    args = parser.parse_args(argv)
    if not args.folder.is_dir():
        parser.error(f"not a folder: {args.folder}")
    rows = grade_folder(args.folder, recursive=args.recursive)
    if not rows:
        print(f"no motion files in {args.folder}", file=sys.stderr)
        return 1
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
