"""The frame :class:`Timeline` of body channels that segments are appended to, and box phases."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generation.data.procedural.arms import ArmMode, natural_arms
from generation.data.procedural.body import BodyStyle, stance
from generation.data.scene import Pose2D

CHANNELS: dict[str, tuple[int, ...]] = {
    "pelvis": (3,), "heading": (), "yaw_osc": (), "pitch": (), "roll": (), "spine_flex": (), "spine_twist": (),
    "spine_side": (), "neck_pitch": (), "neck_yaw": (), "ankle": (2, 3), "foot_yaw": (2,), "foot_pitch": (2,),
    "foot_relax": (2,), "foot_point": (2,),
}
# foot_pitch: planned foot pitch (toe down +) about the foot's yaw; foot_relax in [0, 1] blends the foot
# from that orientation towards the shin's (the ankle relaxed, pointed by foot_point rad) for swing feet.


@dataclass
class BoxPhase:
    kind: str  # "rest" (on the floor), "lift", "carry", "put"
    start: int
    stop: int
    center: np.ndarray | None = None  # floor pose for rest/lift/put
    heading: float = 0.0


class Timeline:
    """Frames of body channels built segment by segment; each segment starts from the last frame."""

    def __init__(self, fps: float, style: BodyStyle, start: Pose2D, rng: np.random.Generator) -> None:
        self.fps = fps
        self.style = style
        self.rng = rng
        first = {name: np.zeros((1,) + shape) for name, shape in CHANNELS.items()}
        first["pelvis"][0] = (start.x, start.y, style.stand_height)
        first["heading"][0] = start.yaw
        first["ankle"][0] = stance(start.xy, start.yaw, style.half_width)
        first["foot_yaw"][0] = start.yaw
        self.blocks: list[dict[str, np.ndarray]] = [first]
        self.arm_schedule: list[tuple[int, int, ArmMode]] = [(0, 1, natural_arms(style))]
        self.events: dict[str, int] = {}
        self.box: list[BoxPhase] = []
        self.box_grasp: np.ndarray | None = None
        self.box_yaw_offset = 0.0
        self.box_carry = np.zeros(3)

    @property
    def frames(self) -> int:
        return sum(len(b["heading"]) for b in self.blocks)

    @property
    def duration(self) -> float:
        return (self.frames - 1) / self.fps

    def last(self, name: str) -> np.ndarray:
        return np.array(self.blocks[-1][name][-1])

    def count(self, seconds: float) -> int:
        return max(1, int(round(seconds * self.fps)))

    def block(self, n: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """n new frames holding the last values, and their times (s) after the last frame."""
        data = {name: np.repeat(self.last(name)[None], n, axis=0) for name in CHANNELS}
        return data, np.arange(1, n + 1) / self.fps

    def append(self, data: dict[str, np.ndarray]) -> None:
        self.blocks.append(data)

    def arms(self, mode: ArmMode, blend: float, start: int | None = None) -> None:
        """Switch the arms to ``mode`` from frame ``start`` (now) with a blend of ``blend`` seconds."""
        self.arm_schedule.append((self.frames if start is None else start, self.count(blend), mode))

    def channels(self) -> dict[str, np.ndarray]:
        return {name: np.concatenate([b[name] for b in self.blocks]) for name in CHANNELS}
