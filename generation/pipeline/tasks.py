"""The paper's evaluation tasks as trials: a random layout, the robot's first view and the instruction.

Few-shot tasks (seen categories, new placements): obstacle avoidance, ball kicking, sofa sitting, box
moving. Zero-shot (the chair category is held out of every training stream): chair navigation and
chair sitting, over the four chair styles. A trial is fixed by (task, seed): its layout comes from
the dataset's scene sampler (:func:`generation.data.scene.sample_scene`), staged with 0-2 distractors
in a random room, seen by the chest camera with the per-sample height and pitch variation; like the
real protocol, the task's prop must be in the first egocentric view (the dataset's image checks).

Everything is expressed in the robot's start frame: the robot stands at the origin facing +x, so
the generated motion (which starts there too) is placed at the robot's pose without a transform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from generation.data.camera import ChestCamera, nominal_chest_camera
from generation.data.instructions import instruction as sample_instruction
from generation.data.samples import ball_within_sight, checked_view, target_in_frame
from generation.data.scene import Pose2D, Scene, sample_scene
from generation.data.scene_props import StagedScene, express, stage
from zerowbc_envs.tasks.interaction.success import TASK_IDS, TaskGoal

# task id -> (the scene sampler's task, prop kind, dataset stream whose view checks apply)
TASK_SCENES: dict[str, tuple[str, str, str]] = {
    "obstacle_avoidance": ("avoid_obstacle", "obstacle", "ego_interaction"),
    "ball_kicking": ("kick_ball", "ball", "ego_interaction"),
    "sofa_sitting": ("sit", "sofa", "ego_interaction"),
    "box_moving": ("carry_box", "box", "ego_interaction"),
    "chair_navigation": ("navigate", "chair", "zero_shot"),
    "chair_sitting": ("sit", "chair", "zero_shot"),
}
FEW_SHOT_TASKS = TASK_IDS[:4]
ZERO_SHOT_TASKS = TASK_IDS[4:]
TASK_CODES = {task: i + 11 for i, task in enumerate(TASK_IDS)}  # distinct from the dataset's stream codes
MAX_DRAWS = 30
DISTRACTORS = (0, 2)


@dataclass(frozen=True)
class Trial:
    """One trial in the robot's start frame: the layout, its props, the camera, the words, the goal."""

    task: str
    seed: int
    staged: StagedScene
    camera: ChestCamera
    instruction: str
    goal: TaskGoal
    # The start frame's pose in the room's (world) frame: new views (closed-loop replanning) are rendered
    # there, since the room's walls stay in the world frame (generation.data.scene_props.express).
    origin: Pose2D = Pose2D(0.0, 0.0, 0.0)

    @property
    def scene(self) -> Scene:
        return self.staged.scene


def task_goal(task: str, staged: StagedScene) -> TaskGoal:
    """The judge's goal of a staged (start-frame) layout."""
    scene = staged.scene
    prop = staged.spec.props[staged.index("target")]
    goal_xy = tuple(scene.target_xy) if task in ("obstacle_avoidance", "box_moving") else None
    return TaskGoal(task, prop, goal_xy=goal_xy, start_xy=(float(scene.start.x), float(scene.start.y)))


def sample_trial(task: str, seed: int, renderer, camera: ChestCamera | None = None) -> tuple[Trial, np.ndarray]:
    """The trial ``(task, seed)`` and its first egocentric image (H, W, 3) uint8.

    ``renderer``: a :class:`generation.data.render.EgoRenderer` (its size is the image size);
    ``camera``: the nominal chest camera (default: the G1's).
    """
    if task not in TASK_SCENES:
        raise ValueError(f"unknown task {task!r}; expected one of {list(TASK_SCENES)}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**63:
        raise ValueError(f"seed must be an integer in 0..2^63-1, got {seed!r}")
    scene_task, kind, stream = TASK_SCENES[task]
    rng = np.random.default_rng([int(seed), TASK_CODES[task]])
    nominal = camera or nominal_chest_camera()
    size = renderer.size
    for _ in range(MAX_DRAWS):
        scene = sample_scene(scene_task, rng, object_kind=kind)
        if task == "ball_kicking":
            scene = ball_within_sight(scene, rng)
        staged = stage(scene, rng, distractors=int(rng.integers(DISTRACTORS[0], DISTRACTORS[1] + 1)))
        cam = nominal.sample(rng)
        if not target_in_frame(staged, cam, scene.start, size):
            continue
        view = checked_view(stream, staged, cam, scene.start, renderer)
        if view is None:
            continue
        local = express(staged, scene.start)
        words = sample_instruction(scene, rng)
        trial = Trial(task, int(seed), local, cam, words, task_goal(task, local), origin=scene.start)
        # The world-frame view, as the dataset renders it (the room's walls stay in the world frame).
        start = scene.start
        return trial, renderer.render_camera(staged.spec, cam, start.x, start.y, start.yaw).rgb
    raise RuntimeError(f"{task} seed {seed}: no layout with the target in view in {MAX_DRAWS} draws")


def describe(trial: Trial) -> dict:
    """The trial's layout in numbers (start frame): for reports."""
    prop = trial.goal.prop
    out = {"task": trial.task, "seed": trial.seed, "instruction": trial.instruction, "prop": prop.kind,
           "prop_style": prop.style, "prop_xy": [round(prop.x, 3), round(prop.y, 3)],
           "prop_distance": round(math.hypot(prop.x, prop.y), 3),
           "camera": {"height": trial.camera.height, "pitch": trial.camera.pitch}}
    if trial.goal.goal_xy is not None:
        out["goal_xy"] = [round(v, 3) for v in trial.goal.goal_xy]
    return out
