"""Configuration of the interactive tracking task: one nested dataclass, validated on construction.

The reward table *is* the config (mjlab style): each term maps to a :class:`RewardTerm`
(weight, kernel width), and ``None`` disables a term. Variants are built with
:func:`dataclasses.replace`, e.g. the paper's ablations in :func:`ablation`.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class RewardTerm:
    """weight * term, where kernel terms are exp(-err^2 / sigma^2) and penalties ignore sigma."""

    weight: float
    sigma: float | None = None

    def __post_init__(self) -> None:
        if self.sigma is not None and self.sigma <= 0:
            raise ValueError(f"reward sigma must be positive, got {self.sigma}")


class TermTable(Mapping):
    """A read-only, picklable name -> RewardTerm table (configs are copied and sent to worker processes)."""

    def __init__(self, terms: Mapping[str, RewardTerm | None]) -> None:
        self._terms = dict(terms)

    def __getitem__(self, name: str) -> RewardTerm | None:
        return self._terms[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._terms)

    def __len__(self) -> int:
        return len(self._terms)

    def __repr__(self) -> str:
        return f"TermTable({self._terms!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self) == dict(other)

    def __hash__(self) -> int:
        return hash(tuple(self._terms.items()))


def _frozen(mapping: Mapping[str, RewardTerm | None]) -> TermTable:
    return TermTable(mapping)


# The paper's regularization table (shared by both reward sets).
REGULARIZATION_TERMS: Mapping[str, RewardTerm | None] = _frozen({
    "action_rate": RewardTerm(-0.1),
    "joint_limit": RewardTerm(-10.0),
    "undesired_contacts": RewardTerm(-0.1),
})

# The paper's task table: interaction terms in world coordinates plus weak joint-space terms.
INTERACTIVE_TERMS: Mapping[str, RewardTerm | None] = _frozen({
    "wrist_pos": RewardTerm(1.0, 0.3),
    "wrist_vel": RewardTerm(1.0, 0.2),
    "foot_pos": RewardTerm(1.0, 0.3),
    "foot_vel": RewardTerm(1.0, 0.2),
    "root_pos": RewardTerm(0.8, 0.2),
    "root_ang_vel": RewardTerm(0.8, 0.4),
    "joint_pos": RewardTerm(0.1, 0.3),
    "joint_vel": RewardTerm(0.4, 3.14),
    **REGULARIZATION_TERMS,
})

# The field's standard (BeyondMimic) tracking terms: the general-tracker baseline and w/o Interact.
GENERAL_TERMS: Mapping[str, RewardTerm | None] = _frozen({
    "anchor_pos": RewardTerm(0.5, 0.3),
    "anchor_ori": RewardTerm(0.5, 0.4),
    "body_pos": RewardTerm(1.0, 0.3),
    "body_ori": RewardTerm(1.0, 0.4),
    "body_lin_vel": RewardTerm(1.0, 1.0),
    "body_ang_vel": RewardTerm(1.0, 3.14),
    **REGULARIZATION_TERMS,
})


@dataclass(frozen=True)
class RewardConfig:
    terms: Mapping[str, RewardTerm | None] = field(default_factory=lambda: INTERACTIVE_TERMS)
    # Isaac Lab / mjlab convention, for which the paper's weights were tuned: reward = sum(w * term) * dt.
    scale_by_dt: bool = True
    # Joint-limit penalty counts joints outside this fraction of their range (centred).
    soft_limit_factor: float = 0.9
    # Contact force above which a non-allowed body counts as an undesired contact [N].
    contact_force_threshold: float = 1.0
    # legged_gym's "only positive rewards": clip each step's total at 0, so that early in training,
    # when exploration noise makes the penalties dominate, ending the episode early does not pay.
    clip_negative: bool = False

    def __post_init__(self) -> None:
        from zerowbc_envs.tasks.tracking.rewards import KERNEL_TERMS, PENALTY_TERMS

        unknown = sorted(set(self.terms) - set(KERNEL_TERMS))
        if unknown:
            raise ValueError(f"unknown reward terms {unknown}; known terms: {list(KERNEL_TERMS)}")
        for name, term in self.terms.items():
            if term is not None and name not in PENALTY_TERMS and term.sigma is None:
                raise ValueError(f"reward term {name!r} is an exp kernel and needs a sigma")
        if not 0 < self.soft_limit_factor <= 1:
            raise ValueError(f"soft_limit_factor must be in (0, 1], got {self.soft_limit_factor}")
        object.__setattr__(self, "terms", _frozen(self.terms))

    def active(self) -> dict[str, RewardTerm]:
        return {name: term for name, term in self.terms.items() if term is not None}


@dataclass(frozen=True)
class CommandConfig:
    """Which future reference frames the command holds (offsets in control steps)."""

    current: tuple[int, ...] = (0,)
    short_horizon: tuple[int, ...] = (1, 2)
    long_horizon: tuple[int, ...] = (5, 10, 15, 20, 25)
    # Ablation switches: zeros keep the 880 layout (w/o Curr., w/o F.C., w/o Interact).
    include_current: bool = True
    include_long_horizon: bool = True
    include_interaction: bool = True

    def __post_init__(self) -> None:
        offsets = self.current + self.short_horizon + self.long_horizon
        if any(k < 0 for k in offsets):
            raise ValueError(f"command offsets must be non-negative, got {offsets}")

    @property
    def offsets(self) -> tuple[int, ...]:
        return self.current + self.short_horizon + self.long_horizon


def _check_numbers(owner: object, rule: str, *names: str) -> None:
    """Every number of the fields ``names`` (scalars or tuples) finite and ``rule``: "> 0", ">= 0" or "any"."""
    for name in names:
        value = getattr(owner, name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or (rule == "> 0" and v <= 0) or (rule == ">= 0" and v < 0):
                raise ValueError(f"{type(owner).__name__}.{name} must be {'finite' if rule == 'any' else rule} "
                                 f"numbers, got {value!r}")


def _check_range(owner: object, *names: str, low: float = -math.inf) -> None:
    """(lo, hi) fields: lo <= hi and lo >= ``low``."""
    for name in names:
        lo, hi = getattr(owner, name)
        if not lo <= hi or lo < low:
            raise ValueError(f"{type(owner).__name__}.{name} must be (low, high) with {low:g} <= low <= high, "
                             f"got {(lo, hi)}")


MAX_RESET_NOISE_SCALE = 10.0
# The torso link weighs about 7.8 kg: removing more than this would leave it massless or negative.
MAX_TORSO_MASS_REMOVED = 5.0


@dataclass(frozen=True)
class TerminationConfig:
    anchor_height: float = 0.25  # |z_pelvis - z_ref| [m]
    anchor_orientation: float = 0.8  # |projected gravity z - reference| (dimensionless)
    end_effector_height: float = 0.25  # any wrist or ankle |z - z_ref| [m]
    enabled: bool = True

    def __post_init__(self) -> None:
        _check_numbers(self, "> 0", "anchor_height", "anchor_orientation", "end_effector_height")


@dataclass(frozen=True)
class ResetNoiseConfig:
    """Uniform half-ranges added to the reference state at reset (reference state initialization)."""

    root_pos: tuple[float, float, float] = (0.05, 0.05, 0.01)
    root_rpy: tuple[float, float, float] = (0.1, 0.1, 0.2)
    root_lin_vel: tuple[float, float, float] = (0.5, 0.5, 0.2)
    root_ang_vel: tuple[float, float, float] = (0.52, 0.52, 0.78)
    joint_pos: float = 0.1
    joint_limit_fraction: float = 0.9  # noisy joints are clipped to this fraction of their range
    scale: float = 1.0  # multiplies every range; 0 starts exactly on the reference

    def __post_init__(self) -> None:
        _check_numbers(self, ">= 0", "root_pos", "root_rpy", "root_lin_vel", "root_ang_vel", "joint_pos", "scale")
        if not 0 < self.joint_limit_fraction <= 1:
            raise ValueError(f"ResetNoiseConfig.joint_limit_fraction must be in (0, 1], got {self.joint_limit_fraction}")
        if self.scale > MAX_RESET_NOISE_SCALE:
            raise ValueError(f"ResetNoiseConfig.scale must be at most {MAX_RESET_NOISE_SCALE} (the ranges are "
                             f"already the field's), got {self.scale}")


@dataclass(frozen=True)
class ObservationNoiseConfig:
    """Uniform noise on the actor's proprioception (the critic sees clean values)."""

    enabled: bool = False
    anchor_ori: float = 0.05
    base_ang_vel: float = 0.2
    joint_pos: float = 0.01
    joint_vel: float = 0.5

    def __post_init__(self) -> None:
        _check_numbers(self, ">= 0", "anchor_ori", "base_ang_vel", "joint_pos", "joint_vel")


@dataclass(frozen=True)
class DomainRandomizationConfig:
    enabled: bool = False
    friction: tuple[float, float] = (0.3, 1.6)
    torso_added_mass: tuple[float, float] = (-1.0, 2.0)  # kg
    torso_com_offset: tuple[float, float, float] = (0.025, 0.05, 0.05)  # half-ranges, m
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.9, 1.1)
    push_interval_s: tuple[float, float] = (1.0, 3.0)
    push_lin_vel: tuple[float, float, float] = (0.5, 0.5, 0.2)
    push_ang_vel: tuple[float, float, float] = (0.52, 0.52, 0.78)
    pushes: bool = True
    # Resets on the warp device (``reset_device(resets="device")``) take one of this many parameter sets,
    # drawn ahead: their derived constants (mj_setConst) are computed on the host, once.
    device_draws: int = 256

    def __post_init__(self) -> None:
        if isinstance(self.device_draws, bool) or not isinstance(self.device_draws, int) or self.device_draws < 1:
            raise ValueError(f"device_draws must be an integer >= 1, got {self.device_draws!r}")
        _check_numbers(self, "> 0", "friction", "kp_scale", "kd_scale", "push_interval_s")
        _check_numbers(self, "any", "torso_added_mass")
        _check_numbers(self, ">= 0", "torso_com_offset", "push_lin_vel", "push_ang_vel")
        _check_range(self, "friction", "kp_scale", "kd_scale", "push_interval_s", low=0.0)
        _check_range(self, "torso_added_mass", low=-MAX_TORSO_MASS_REMOVED)


# Robot bodies whose contact with a prop of a kind is the task, not an undesired contact: sitting on
# a sofa or chair (pelvis, hip links, thighs), carrying a box (forearms and wrists). Feet and the
# wrist_yaw hands may touch anything anyway (g1.CONTACT_ALLOWED_BODIES).
_SEAT_BODIES = ("pelvis",) + tuple(f"{side}_hip_{axis}_link" for side in ("left", "right")
                                   for axis in ("pitch", "roll", "yaw"))
_FOREARM_BODIES = tuple(f"{side}_{link}_link" for side in ("left", "right")
                        for link in ("elbow", "wrist_roll", "wrist_pitch"))
PROP_CONTACT_BODIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("sofa", _SEAT_BODIES), ("chair", _SEAT_BODIES), ("box", _FOREARM_BODIES),
)


@dataclass(frozen=True)
class SceneConfig:
    """Props of the clips' scenes in the physics (zerowbc_envs.scene.pool).

    ``pool``: template bodies per prop kind, e.g. ``{"sofa": 1, "box": 2}``; None sizes it from the
    motion library (the most props of each kind any clip names), so that a library without scenes
    keeps the empty floor and its model unchanged. A clip that names more props of a kind than the
    pool holds is refused. ``allowed_contacts``: per prop kind, the robot bodies whose contact with
    such a prop is not an undesired contact. ``enabled=False`` ignores the clips' scenes.
    """

    enabled: bool = True
    pool: tuple[tuple[str, int], ...] | None = None
    allowed_contacts: tuple[tuple[str, tuple[str, ...]], ...] = PROP_CONTACT_BODIES

    def __post_init__(self) -> None:
        from zerowbc_envs.scene.pool import PropPool
        from zerowbc_envs.scene.props import PROP_KINDS

        if self.pool is not None:
            object.__setattr__(self, "pool", PropPool(self.pool).counts)  # validates kinds and counts
        allowed = dict(self.allowed_contacts.items() if isinstance(self.allowed_contacts, Mapping)
                       else self.allowed_contacts)
        for kind, bodies in allowed.items():
            if kind not in PROP_KINDS:
                raise ValueError(f"scene.allowed_contacts: unknown prop kind {kind!r}; expected one of {PROP_KINDS}")
            if isinstance(bodies, str) or not all(isinstance(b, str) and b for b in bodies):
                raise ValueError(f"scene.allowed_contacts[{kind!r}] must be a tuple of robot body names, got {bodies!r}")
        object.__setattr__(self, "allowed_contacts", tuple((k, tuple(v)) for k, v in allowed.items()))


INFO_FORMATS = ("nested", "flat")
# "mujoco": C MuJoCo, one MjData per environment on the host's cores; "warp": MuJoCo Warp, one world per
# environment on ``warp_device`` (float32; zerowbc_envs.tasks.tracking.warp_physics says what differs).
BACKENDS = ("mujoco", "warp")


@dataclass(frozen=True)
class TrackingEnvConfig:
    """Everything that defines the task. Build variants with dataclasses.replace."""

    motions: str = "builtin"  # "builtin", a motion file, or a folder of motion files
    strict_motions: bool = False  # a folder's unreadable files are an error (else listed and left out)
    robot_mjcf: str | None = None  # an external official G1 MJCF instead of the built-in model
    decimation: int = 4  # physics 200 Hz, policy 50 Hz
    episode_length_s: float = 10.0
    min_remaining_frames: int = 25  # start frames leave at least this many reference frames
    action_clip: float | None = None  # None: per-joint bounds that cover the joint range
    command: CommandConfig = field(default_factory=CommandConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    reset_noise: ResetNoiseConfig = field(default_factory=ResetNoiseConfig)
    observation_noise: ObservationNoiseConfig = field(default_factory=ObservationNoiseConfig)
    domain_randomization: DomainRandomizationConfig = field(default_factory=DomainRandomizationConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    render_camera: str = "tracking"  # "tracking" (follows the robot) or "chest_camera" (egocentric)
    render_size: tuple[int, int] = (480, 640)  # height, width
    num_threads: int | None = None  # physics threads of the vector env; None = one per core
    # "nested": info["reward_terms"]["foot_pos"], ...; "flat": info["reward_terms.foot_pos"], numbers only
    # (no clip name, no termination name), the layout TorchRL's GymEnv info reader takes.
    info_format: str = "nested"
    backend: str = "mujoco"  # the physics: one of BACKENDS
    warp_device: str = "cpu"  # backend="warp": the warp device, "cpu", "cuda" or "cuda:N"

    def __post_init__(self) -> None:
        if self.info_format not in INFO_FORMATS:
            raise ValueError(f"info_format must be one of {INFO_FORMATS}, got {self.info_format!r}")
        self._check_backend()
        if self.decimation < 1:
            raise ValueError(f"decimation must be >= 1, got {self.decimation}")
        if self.episode_length_s <= 0:
            raise ValueError(f"episode_length_s must be positive, got {self.episode_length_s}")
        if self.render_camera not in ("tracking", "chest_camera"):
            raise ValueError(f"render_camera must be 'tracking' or 'chest_camera', got {self.render_camera!r}")
        height, width = self.render_size
        if not all(isinstance(v, int) and not isinstance(v, bool) and 16 <= v <= 4096 for v in (height, width)):
            raise ValueError(f"render_size must be (height, width) in pixels, 16-4096 each, got {self.render_size}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads must be >= 1 or None, got {self.num_threads}")
        if self.min_remaining_frames < 1:
            raise ValueError(f"min_remaining_frames must be >= 1, got {self.min_remaining_frames}")
        if self.action_clip is not None and not (math.isfinite(self.action_clip) and self.action_clip > 0):
            raise ValueError(f"action_clip must be a positive number or None, got {self.action_clip}")
        if not math.isfinite(self.episode_length_s):
            raise ValueError(f"episode_length_s must be finite, got {self.episode_length_s}")

    def _check_backend(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if not (isinstance(self.warp_device, str) and re.fullmatch(r"cpu|cuda(:\d+)?", self.warp_device)):
            raise ValueError(f"warp_device must be 'cpu', 'cuda' or 'cuda:N', got {self.warp_device!r}")
        if self.backend != "warp":
            return
        if importlib.util.find_spec("mujoco_warp") is None:
            raise ImportError("backend='warp' needs MuJoCo Warp: pip install -e .[warp]")
        if self.scene.pool:
            # Pool props are compiled in (even with scenes off), resized per environment and placed as mocap
            # bodies: none of it is batched on warp.
            raise ValueError(f"backend='warp' simulates the G1 on the empty floor only, got scene.pool="
                             f"{self.scene.pool}; use backend='mujoco' for scenes with props")

    @classmethod
    def for_training(cls, **changes: Any) -> TrackingEnvConfig:
        """The env the project's trainer learns on (``agents.torchrl.train.TrainConfig``'s defaults).

        The defaults are the paper's task as it is evaluated. With them a fresh Gaussian policy
        (std 1) earns a negative reward per step (the action-rate penalty outweighs the tracking
        terms), so ending the episode early pays and PPO first learns to fall. This preset clips
        each step's total at 0 (``rewards.clip_negative``, legged_gym's "only positive rewards"),
        and turns on domain randomization and observation noise, as the shipped tracker was
        trained. ``changes`` replace top-level fields, e.g. ``for_training(motions="clips/")``.
        """
        preset = cls(
            rewards=RewardConfig(clip_negative=True),
            domain_randomization=DomainRandomizationConfig(enabled=True),
            observation_noise=ObservationNoiseConfig(enabled=True),
        )
        return dataclasses.replace(preset, **changes)

    @property
    def physics_dt(self) -> float:
        return 0.005

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.decimation

    @property
    def max_episode_steps(self) -> int:
        return int(round(self.episode_length_s / self.control_dt))


# The paper's variants; 'general' and 'wo_interact' are one configuration (DESIGN.md).
VARIANTS: tuple[str, ...] = ("ours", "wo_curr", "wo_as", "wo_fc", "wo_interact", "general")


def ablation(name: str, base: TrackingEnvConfig | None = None) -> TrackingEnvConfig:
    """The paper's variants: 'ours', 'wo_curr', 'wo_fc', 'wo_interact', 'general' (SONIC-style baseline).

    'wo_as' (no adaptive scheduling) is a sampler choice of the trainer, not an env change.
    """
    base = base or TrackingEnvConfig()
    command = base.command
    if name in ("ours", "wo_as"):
        return base
    if name == "wo_curr":
        return dataclasses.replace(base, command=dataclasses.replace(command, include_current=False))
    if name == "wo_fc":
        return dataclasses.replace(base, command=dataclasses.replace(command, include_long_horizon=False))
    if name in ("wo_interact", "general"):
        return dataclasses.replace(
            base,
            command=dataclasses.replace(command, include_interaction=False),
            rewards=dataclasses.replace(base.rewards, terms=GENERAL_TERMS),
        )
    raise ValueError(f"unknown ablation {name!r}; choose one of {', '.join(VARIANTS)}")
