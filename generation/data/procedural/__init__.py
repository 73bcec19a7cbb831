"""Procedural SMPL human motions that perform the dataset's tasks in a given :class:`Scene`.

Entry points: :func:`generate` (scene, rng, fps) -> :class:`SMPLMotion` with a templated
instruction, and :func:`generate_with_info` (also event frames, the carried box's trajectory, IK
residuals). The generator composes small building blocks on a frame :class:`Timeline`:

* a **path planner** (:func:`plan_path`, :func:`plan_detour`): cubic Hermite curves from the
  current pose to a goal pose, a detour past an obstacle with clearance;
* a **gait generator** (:func:`walk`): footfalls every step length along the path, alternating
  feet a half step-width either side; stance feet planted flat, the heel rising about the planted
  toe before toe-off; swing feet on minimum-jerk paths, lifted early, landing flat; the pelvis
  progresses midway between the feet in double support with lateral sway, pelvic rotation and
  list; the arms swing against the legs (:func:`natural_arms`);
* **task segments**: :func:`turn` (stepping turn in place), :func:`stand` (idle sway, breathing,
  looking around), :func:`kick`, :func:`sit_down`, :func:`bend_pose` blends to grasp / lift / put
  down a box, :func:`raise_arms`, :func:`wave_arm`; the arms switch modes with minimum-jerk blends;
* an **analytic body solver** (:func:`solve_body`): the pelvis, spine and neck are posed
  directly; legs and arms by two-link inverse kinematics (:func:`two_link_ik`) on the neutral SMPL
  skeleton's rest offsets (hip-knee-ankle to the planned ankle, the knee pointing along the foot;
  shoulder-elbow-wrist to a wrist target, the elbow towards a pole), the ankle giving the planned
  foot orientation (flat in stance, relaxed with the shin in mid swing).

Every channel is continuous across segments (each segment starts from the previous one's last
frame, blends are minimum-jerk), the pelvis and trunk channels are lightly smoothed, and the
pelvis is lowered where a leg could not reach its planted foot, so stance feet do not slide.

World: Z-up, facing +x at zero heading (``up_axis='z'``); global orientation
``R_z(heading) . Y_UP_TO_Z_UP . R_x(pitch)``. In the body (SMPL) frame x is left, y up, z forward.

Modules: :mod:`.body` (skeleton constants, limb lengths, :class:`BodyStyle`), :mod:`.arms` (arm
modes), :mod:`.timeline` (:class:`Timeline`), :mod:`.gait` (leg and trunk segments), :mod:`.solve`
(:func:`solve_body`), :mod:`.tasks` (task builders and the entry points).
"""

from __future__ import annotations

from generation.data.procedural.arms import (
    ArmContext,
    ArmMode,
    box_arms,
    natural_arms,
    raise_arms,
    sitting_arms,
    wave_arm,
)
from generation.data.procedural.body import (
    ANKLE,
    ANKLE_BACK,
    ANKLE_SOLE,
    ARM_LENGTH,
    ARM_REACH,
    COLLAR,
    ELBOW,
    ELBOW_HINGE,
    FPS,
    HIP,
    HIP_DROP,
    KNEE,
    KNEE_HINGE,
    LEG_LENGTH,
    LEG_REACH,
    MAX_DURATION,
    MIN_DURATION,
    NECK,
    SHOULDER,
    SIDE,
    SPINE,
    SPINE_SHARE,
    STEP_MAX,
    TOE,
    WRIST,
    BodyStyle,
    stance,
)
from generation.data.procedural.gait import bend_pose, heel_off, kick, sit_down, stand, turn, walk
from generation.data.procedural.solve import SolvedBody, solve_body, torso_forward_kinematics
from generation.data.procedural.tasks import TASK_BUILDERS, ProceduralMotion, generate, generate_with_info
from generation.data.procedural.timeline import CHANNELS, BoxPhase, Timeline

__all__ = [
    "ANKLE", "ANKLE_BACK", "ANKLE_SOLE", "ARM_LENGTH", "ARM_REACH", "ArmContext", "ArmMode", "BodyStyle",
    "BoxPhase", "CHANNELS", "COLLAR", "ELBOW", "ELBOW_HINGE", "FPS", "HIP", "HIP_DROP", "KNEE", "KNEE_HINGE",
    "LEG_LENGTH", "LEG_REACH", "MAX_DURATION", "MIN_DURATION", "NECK", "ProceduralMotion", "SHOULDER", "SIDE",
    "SPINE", "SPINE_SHARE", "STEP_MAX", "SolvedBody", "TASK_BUILDERS", "TOE", "Timeline", "WRIST", "bend_pose",
    "box_arms", "generate", "generate_with_info", "heel_off", "kick", "natural_arms", "raise_arms", "sit_down",
    "sitting_arms", "solve_body", "stance", "stand", "torso_forward_kinematics", "turn", "walk", "wave_arm",
]
