"""Closed-loop replanning: every ``replan_every_s`` a new short plan from the robot's current view.

Beyond the paper, whose stated limitation is open-loop execution in static scenes. A trial starts
as the open-loop one (:mod:`generation.pipeline.trial`) with a short first plan, then, every
``replan_every_s`` of simulated time:

1. **view**: the chest camera rendered from the robot's current pelvis pose (x, y, yaw in the
   trial's world frame), with the props where the physics has them now (a kicked ball, a moved sofa);
2. **generate**: ``horizon`` new motion tokens (:class:`ClosedLoopConfig`), continuing the code
   stream executed so far (``prefix_codes``, the generator's short-horizon mode) or, with
   ``context_tokens=0``, a fresh answer from the new view; decoded by the VQ-VAE;
3. **place and retarget**: the new part of the motion, brought to the origin facing +x, is turned
   and moved to the robot's current pelvis pose in the start frame, then retargeted (pelvis path
   unscaled) and its last pose held;
4. **splice** (:func:`generation.pipeline.splice.splice`): from the tracked frame the reference blends
   over ``blend_s`` into the plan, and the env tracks it from the next step on, its physics
   untouched (:meth:`~zerowbc_envs.tasks.tracking.env.G1InteractiveTrackingEnv.replace_reference`).

**Latency.** Simulated time stands still while a plan is made, so with ``latency_s = 0`` the robot
waits for the generator, which no real robot can. ``latency_s`` models the real system's delay (the
paper's is about 0.4 s): the plan from the view at time t is applied at t + latency_s, from its own
frame at latency_s, and until then the old plan is tracked. Each replan's wall time per stage
(render, generation, decoding, retargeting, splicing) is recorded either way.

**Horizon.** A plan must cover the interval until the next one is applied, ``replan_every_s +
latency_s``, or the reference would stop mid-stride on the held pose. The default horizon is the
fewest tokens that do: 8 at 1 s (8 tokens are 32 frames at 30 fps, 1.03 s between the first and the
last). The paper's 4 tokens (0.5 s) are about streaming latency on a GPU; here they would need a
replan every 0.4 s, twice the views and generations, for the same feedback.

The trial ends when the last plan (the generator ended its answer, or ``max_duration_s`` passed)
has played out and held its last pose for the pipeline's ``hold_s``. With a policy the trial runs
in the physics (:class:`~generation.pipeline.worlds.PhysicalWorld`); without one the robot follows
the reference exactly (:class:`~generation.pipeline.worlds.KinematicWorld`), the planning alone.
Both judge the final spliced reference kinematically; the physics also physically.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from generation.data.scene import Pose2D
from generation.data.scene_props import StagedScene, compose_pose, place
from generation.pipeline.dynamic import Displacement, PropMove, moved_goal, plan_move
from generation.pipeline.splice import canonical_start, place_motion, splice
from generation.pipeline.tasks import Trial
from generation.pipeline.trial import PipelineConfig, Policy, TrackedTrial, scene_retargeter, to_clip
from generation.pipeline.worlds import KinematicWorld, PhysicalWorld
from generation.retarget.ik import Retargeter
from generation.smpl.motion import SMPLMotion
from generation.vlm.modality import ablate
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.tasks.interaction.record import clip_body_track
from zerowbc_envs.tasks.interaction.success import TaskGoal, Verdict, judge_kinematic, judge_physical

FRAMES_PER_TOKEN = 4
MOTION_FPS = 30.0  # the generator's motions
TOKEN_S = FRAMES_PER_TOKEN / MOTION_FPS
_EPS = 1e-9


def covered_s(tokens: int) -> float:
    """Seconds between the first and the last frame of ``tokens`` decoded tokens."""
    return (FRAMES_PER_TOKEN * tokens - 1) / MOTION_FPS


def fewest_tokens(seconds: float) -> int:
    """The fewest tokens whose frames cover ``seconds``."""
    return math.ceil((seconds * MOTION_FPS + 1) / FRAMES_PER_TOKEN - _EPS)



def add_replanning_arguments(parser) -> None:
    """The closed loop's settings on a command line (``zerowbc run``, ``benchmarks/tasks.py``)."""
    parser.add_argument("--replan-every", dest="replan_every", type=float, default=1.0,
                        help="closed loop: s between views")
    parser.add_argument("--horizon", type=int, help="closed loop: tokens per plan (default: the fewest that cover "
                                                    "the interval until the next plan, 8 at 1 s)")
    parser.add_argument("--latency-s", dest="latency_s", type=float, default=0.0,
                        help="closed loop: simulated delay from a view to its plan's use (the real system's ~0.4 s)")

@dataclass(frozen=True)
class ClosedLoopConfig:
    """Settings of closed-loop replanning (see the module docstring).

    replan_every_s: simulated seconds between views; horizon_tokens: new tokens per plan (None: the
    fewest that cover ``replan_every_s + latency_s``); context_tokens: executed codes fed back as the
    answer so far (None: all of them; 0: every plan a fresh answer from its view); blend_s: the
    splice's blend; latency_s: simulated delay from a view to its plan's use; max_duration_s: no view
    is taken after this much simulated time. The fed-back stream is also capped by the generator's own
    answer limit (``settings.max_tokens``); ``PipelineConfig.max_tokens`` caps open-loop answers only.
    """

    replan_every_s: float = 1.0
    horizon_tokens: int | None = None
    context_tokens: int | None = None
    blend_s: float = 0.3
    latency_s: float = 0.0
    max_duration_s: float = 15.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.replan_every_s) and TOKEN_S <= self.replan_every_s <= 10.0):
            raise ValueError(f"replan_every_s must be in [{TOKEN_S:.3f}, 10] s (one token to 10 s), "
                             f"got {self.replan_every_s}")
        if not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s < self.replan_every_s):
            raise ValueError(f"latency_s must be in [0, replan_every_s = {self.replan_every_s}) s (one plan "
                             f"pending at a time), got {self.latency_s}")
        if not (math.isfinite(self.blend_s) and 0.0 <= self.blend_s <= 1.0):
            raise ValueError(f"blend_s must be in [0, 1] s, got {self.blend_s}")
        if not (math.isfinite(self.max_duration_s) and 0.0 < self.max_duration_s <= 120.0):
            raise ValueError(f"max_duration_s must be in (0, 120] s, got {self.max_duration_s}")
        for name, low in (("horizon_tokens", 1), ("context_tokens", 0)):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 1000):
                raise ValueError(f"{name} must be an integer in {low}..1000 or None, got {value!r}")
        need = self.replan_every_s + self.latency_s
        if self.horizon_tokens is not None and covered_s(self.horizon_tokens) + _EPS < need:
            raise ValueError(f"horizon_tokens {self.horizon_tokens} cover {covered_s(self.horizon_tokens):.3f} s, less "
                             f"than replan_every_s + latency_s = {need:.3f} s: the reference would stop mid-stride "
                             f"(at least {fewest_tokens(need)} tokens)")

    @property
    def horizon(self) -> int:
        """New tokens per plan."""
        if self.horizon_tokens is not None:
            return self.horizon_tokens
        return fewest_tokens(self.replan_every_s + self.latency_s)


@dataclass
class Plan:
    """One plan: its new codes, whether the answer ended, the motion placed at the robot, its G1 clip."""

    codes: np.ndarray
    ended: bool
    motion: SMPLMotion
    clip: MotionClip
    seconds: dict[str, float]


class Planner:
    """Short plans from a :class:`generation.vlm.model.MotionGenerator`, placed at the robot and retargeted."""

    def __init__(self, generator, scene: SceneSpec, pipeline: PipelineConfig, retargeter: Retargeter | None = None):
        self.generator, self.scene, self.pipeline = generator, scene, pipeline
        self.retargeter = retargeter or scene_retargeter(pipeline)

    @property
    def max_tokens(self) -> int:
        return self.generator.settings.max_tokens

    def plan(self, image: np.ndarray | None, instruction: str, pose: Pose2D, context: np.ndarray,
             horizon: int) -> Plan | None:
        """``horizon`` new codes after ``context`` for this view, as a clip starting at ``pose`` (start frame);
        None when the answer ends without a new code."""
        t0 = time.perf_counter()
        answer = self.generator.generate_tokens(image, instruction, prefix_codes=context, horizon=horizon)
        t1 = time.perf_counter()
        if len(answer.codes) == 0:
            return None
        # The decoder sees the whole stream (its context shapes the new frames); the new part is kept.
        motion = self.generator.decode_codes(np.concatenate((context, answer.codes)), text=instruction)
        first = FRAMES_PER_TOKEN * len(context)
        new = dataclasses.replace(motion, pose=motion.pose[first:], trans=motion.trans[first:])
        placed = place_motion(canonical_start(new), pose)
        t2 = time.perf_counter()
        clip = to_clip(placed, self.scene, self.pipeline, self.retargeter)
        t3 = time.perf_counter()
        return Plan(np.asarray(answer.codes, np.int64), bool(answer.ended), placed, clip,
                    {"generation": t1 - t0, "decoding": t2 - t1, "retargeting": t3 - t2})


@dataclass
class ReplanRecord:
    """One plan: when its view was taken and when it was applied (simulated s), from where, and its wall times."""

    capture_s: float
    pose: Pose2D
    context: int
    tokens: int
    ended: bool
    seconds: dict[str, float]
    apply_s: float | None = None

    @property
    def wall_s(self) -> float:
        return float(sum(self.seconds.values()))

    def to_dict(self) -> dict:
        return {"capture_s": round(self.capture_s, 3), "apply_s": None if self.apply_s is None else round(self.apply_s, 3),
                "pose": [round(self.pose.x, 3), round(self.pose.y, 3), round(self.pose.yaw, 3)],
                "context_tokens": self.context, "tokens": self.tokens, "ended": self.ended,
                "seconds": {k: round(v, 4) for k, v in self.seconds.items()}, "wall_s": round(self.wall_s, 4)}


@dataclass
class ClosedLoopResult:
    trial: Trial
    goal: TaskGoal  # what was judged: the trial's goal, or after a move the moved prop's
    clip: MotionClip  # the final spliced reference
    replans: list[ReplanRecord]
    kinematic: Verdict
    physical: Verdict | None
    tracked: TrackedTrial | None
    move: Displacement | None
    config: ClosedLoopConfig
    executed_tokens: int  # the code stream the final reference plays (each plan up to the next view, the last whole)
    seconds: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict:
        return {"task": self.trial.task, "seed": self.trial.seed, "instruction": self.trial.instruction,
                "closed_loop": {**dataclasses.asdict(self.config), "horizon": self.config.horizon},
                "move": None if self.move is None else self.move.to_dict(),
                "tokens": self.executed_tokens, "generated_tokens": sum(r.tokens for r in self.replans),
                "reference_s": round(self.clip.duration, 2),
                "kinematic": self.kinematic.to_dict(),
                "physical": None if self.physical is None else self.physical.to_dict(),
                "latency": latency_summary(self.replans, self.config.latency_s),
                "replans": [r.to_dict() for r in self.replans],
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()}}


def latency_summary(replans: list[ReplanRecord], latency_s: float = 0.0) -> dict:
    """Median and max wall seconds per stage over the replans made during the episode (after the first plan)."""
    during = replans[1:]
    if not during:
        return {"replans": 0}
    stages = sorted({k for r in during for k in r.seconds})
    out: dict = {"replans": len(during)}
    for stage in [*stages, "wall"]:
        values = np.array([r.wall_s if stage == "wall" else r.seconds.get(stage, 0.0) for r in during])
        out[stage] = {"median": round(float(np.median(values)), 4), "max": round(float(values.max()), 4)}
    # The robot waits (simulated time stops) for every plan unless a delay is modelled; then: was it met?
    out["robot_waits"] = latency_s == 0.0
    if latency_s > 0:
        out["within_latency"] = int(sum(r.wall_s <= latency_s for r in during))
    return out


def render_view(renderer, trial: Trial, pose: Pose2D, props: SceneSpec) -> np.ndarray:
    """The chest camera's image (H, W, 3) of a robot at ``pose`` among ``props`` (both in the start frame)."""
    world = place(StagedScene(trial.scene, props, trial.staged.roles), trial.origin).spec
    at = compose_pose(trial.origin, pose)
    return renderer.render_camera(world, trial.camera, at.x, at.y, at.yaw).rgb


def run_closed_loop(trial: Trial, image: np.ndarray, generator, renderer, policy: Policy | None = None,
                    config: ClosedLoopConfig | None = None, pipeline: PipelineConfig | None = None,
                    retargeter: Retargeter | None = None, move: PropMove | None = None, variant: str = "ours",
                    video: bool = False, inset: Callable | None = None) -> ClosedLoopResult:
    """A closed-loop trial from its first view: in the physics under ``policy``, or kinematically without one.

    ``generator``: a local :class:`~generation.vlm.model.MotionGenerator` (the short-horizon mode is not
    served over HTTP); ``renderer``: the :class:`~generation.data.render.EgoRenderer` of the first view
    (its size is the views' size); ``move``: the dynamic variant.
    """
    config = config or ClosedLoopConfig()
    pipeline = pipeline or PipelineConfig()
    planner = Planner(generator, trial.staged.spec, pipeline, retargeter)
    displacement = plan_move(trial, move) if move is not None else None
    start = time.perf_counter()
    seen, text = ablate(image, trial.instruction, pipeline.modality)
    first = planner.plan(seen, text, Pose2D(0.0, 0.0, 0.0), np.zeros(0, np.int64), config.horizon)
    if first is None:
        raise RuntimeError("the generator answered without motion tokens")
    replans = [ReplanRecord(0.0, Pose2D(0.0, 0.0, 0.0), 0, len(first.codes), first.ended,
                            {"render": 0.0, **first.seconds}, apply_s=0.0)]
    episode_s = config.max_duration_s + covered_s(config.horizon) + pipeline.hold_s + 2.0
    world = (KinematicWorld(first.clip) if policy is None else
             PhysicalWorld(first.clip, policy, pipeline, trial.staged.index("target"), trial.seed, episode_s,
                           variant=variant, video=video, inset=inset))
    try:
        executed = _drive(world, trial, planner, renderer, config, first, replans, displacement, pipeline.modality)
        planning = sum(r.wall_s for r in replans)
        goal = trial.goal if displacement is None else moved_goal(trial.goal, displacement)
        kinematic = judge_kinematic(goal, clip_body_track(world.reference))
        tracked = physical = None
        if isinstance(world, PhysicalWorld):
            tracked = world.tracked()
            physical = judge_physical(goal, tracked.body, tracked.props)
    finally:
        world.close()
    total = time.perf_counter() - start
    return ClosedLoopResult(trial, goal, world.reference, replans, kinematic, physical, tracked, displacement, config,
                            len(executed),
                            {"planning": planning, "tracking" if policy is not None else "stepping": total - planning})


def track_with_move(trial: Trial, clip: MotionClip, policy: Policy, move: PropMove,
                    pipeline: PipelineConfig | None = None, variant: str = "ours", video: bool = False,
                    inset: Callable | None = None) -> tuple[TaskGoal, Verdict, TrackedTrial, Displacement]:
    """Open-loop execution of ``clip`` (a trial's clip) with the task prop displaced: the dynamic variant
    without replanning. Returns the moved goal, the physical verdict on it, the tracks and the move."""
    pipeline = pipeline or PipelineConfig()
    displacement = plan_move(trial, move)
    world = PhysicalWorld(clip, policy, pipeline, trial.staged.index("target"), trial.seed, clip.duration + 1.0,
                          variant=variant, video=video, inset=inset)
    try:
        _drive(world, trial, None, None, ClosedLoopConfig(), None, [], displacement, pipeline.modality)
        tracked = world.tracked()
    finally:
        world.close()
    goal = moved_goal(trial.goal, displacement)
    return goal, judge_physical(goal, tracked.body, tracked.props), tracked, displacement


def feedback(executed: list[int], context_tokens: int | None) -> np.ndarray:
    """The codes fed back as the answer so far: all executed ones (None), none (0), or the last ``n``."""
    keep = len(executed) if context_tokens is None else min(context_tokens, len(executed))
    return np.asarray(executed[len(executed) - keep:], dtype=np.int64)


def _drive(world, trial: Trial, planner: Planner | None, renderer, config: ClosedLoopConfig, plan: Plan | None,
           replans: list[ReplanRecord], displacement: Displacement | None, modality: str) -> list[int]:
    """Step ``world`` to its end: the prop's move, views and plans on schedule (none without a first
    ``plan``), splices when they are due. Returns the executed code stream."""
    played: list[int] = []  # the code stream before the current plan: each plan's codes up to the next view
    blend = int(round(config.blend_s / world.dt))
    replanning = plan is not None and not plan.ended
    next_view, pending, moved = config.replan_every_s, None, displacement is None
    while True:
        now = world.steps * world.dt
        if not moved and now >= displacement.time_s - _EPS:
            world.move(displacement)
            moved = True
        if replanning and pending is None and now >= next_view - _EPS:
            next_view += config.replan_every_s
            due = int(now / TOKEN_S + 0.5)  # tokens of motion since the start
            stream = played + plan.codes[:max(0, min(len(plan.codes), due - len(played)))].tolist()
            context = feedback(stream, config.context_tokens)
            if now >= config.max_duration_s - _EPS or len(context) + config.horizon > planner.max_tokens:
                replanning = False
            else:
                t0 = time.perf_counter()
                pose = world.pose()
                view = render_view(renderer, trial, pose, world.props())
                seen, text = ablate(view, trial.instruction, modality)
                render_s = time.perf_counter() - t0
                new = planner.plan(seen, text, pose, context, config.horizon)
                if new is None:  # the answer ended: the last plan plays out
                    replanning = False
                else:
                    record = ReplanRecord(now, pose, len(context), len(new.codes), new.ended,
                                          {"render": render_s, **new.seconds})
                    replans.append(record)
                    pending = (now + config.latency_s, new, record, stream)
        if pending is not None and now >= pending[0] - _EPS:
            _, new, record, played = pending
            t0 = time.perf_counter()
            offset = int(round((now - record.capture_s) / world.dt))  # the plan's frames since its view
            world.replace(splice(world.reference, world.frame, new.clip, offset, blend), world.frame)
            record.seconds["splicing"] = time.perf_counter() - t0
            record.apply_s, plan, pending = now, new, None
            replanning = replanning and not new.ended
        if world.step():
            return played + ([] if plan is None else plan.codes.tolist())
