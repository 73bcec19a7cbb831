"""Tracks for the task judges (:mod:`zerowbc_envs.tasks.interaction.success`), read from MuJoCo or a clip.

:class:`TrialRecorder` samples one world's ``MjData`` once per control step: the robot's pelvis,
heading, torso tilt, wrists and feet, the task prop's position, and the contact forces between the
robot and each prop (``mj_contactForce`` over the active contacts: a few dozen per step, so a
Python loop over them costs little next to the physics). :func:`clip_body_track` gives the same
body track for a reference clip, for the kinematic judge.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.interaction.success import BodyTrack, PropTrack
from zerowbc_envs.tasks.tracking.config import PROP_CONTACT_BODIES
from zerowbc_envs.utils import rotations as rot

TORSO_BODY = "torso_link"
WRIST_BODIES = ("left_wrist_yaw_link", "right_wrist_yaw_link")
SEAT_BODIES: tuple[str, ...] = dict(PROP_CONTACT_BODIES)["sofa"]


def tilt_of(quat: np.ndarray) -> np.ndarray:
    """Angle (rad) between a body's z axis and the vertical, for wxyz quaternions (..., 4)."""
    up = rot.quat_rotate(quat, np.broadcast_to([0.0, 0.0, 1.0], np.shape(quat)[:-1] + (3,)))
    return np.arccos(np.clip(up[..., 2], -1.0, 1.0))


class TrialRecorder:
    """Samples the robot and the props of one world at each call of :meth:`record`.

    ``target_body``: the task prop's body id; ``prop_bodies``: every prop body that may be touched
    (the task prop included).
    """

    def __init__(self, model: mujoco.MjModel, target_body: int, prop_bodies: Sequence[int]) -> None:
        body = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
        self.model = model
        root = body(g1.ROOT_BODY)
        self.pelvis, self.torso = root, body(TORSO_BODY)
        self.wrists = np.array([body(n) for n in WRIST_BODIES])
        self.feet = np.array([body(n) for n in g1.FOOT_BODIES])
        self.is_robot = model.body_rootid == root
        self.seat_bodies = {body(n) for n in SEAT_BODIES}
        self.target_body = int(target_body)
        self.prop_of_body = np.full(model.nbody, -1)
        for i, b in enumerate(prop_bodies):
            self.prop_of_body[b] = i
        self.num_props = len(prop_bodies)
        self.robot_weight = float(model.body_subtreemass[root] * -model.opt.gravity[2])
        self._rows: list[np.ndarray] = []
        self._wrench = np.zeros(6)

    def record(self, data: mujoco.MjData) -> None:
        x = data.xpos
        forces = np.zeros((self.num_props, 3))
        support = 0.0
        for i in range(data.ncon):
            contact = data.contact[i]
            b1, b2 = (int(self.model.geom_bodyid[g]) for g in contact.geom)
            if self.is_robot[b1] == self.is_robot[b2]:
                continue
            robot, prop = (b1, b2) if self.is_robot[b1] else (b2, b1)
            index = self.prop_of_body[self.model.body_rootid[prop]]
            if index < 0:
                continue
            mujoco.mj_contactForce(self.model, data, i, self._wrench)
            force = contact.frame.reshape(3, 3).T @ self._wrench[:3]  # on geom2's body, in the world
            on_robot = force if robot == b2 else -force
            forces[index] += on_robot
            if robot in self.seat_bodies and self.model.body_rootid[prop] == self.target_body:
                support += on_robot[2]
        norms = np.linalg.norm(forces, axis=-1)
        target = self.prop_of_body[self.target_body]
        self._rows.append(np.concatenate((
            [data.time, rot.yaw_of(data.xquat[self.pelvis]), tilt_of(data.xquat[self.torso])],
            x[self.pelvis], x[self.wrists].ravel(), x[self.feet].ravel(), x[self.target_body],
            [max(support, 0.0), norms[target] if target >= 0 else 0.0, norms.max(initial=0.0)],
        )))

    def __len__(self) -> int:
        return len(self._rows)

    def _table(self) -> np.ndarray:
        if len(self._rows) < 2:
            raise ValueError("record at least two steps before reading the tracks")
        return np.stack(self._rows)

    def body_track(self) -> BodyTrack:
        t = self._table()
        return BodyTrack(time=t[:, 0], heading=t[:, 1], tilt=t[:, 2], pelvis=t[:, 3:6],
                         wrists=t[:, 6:12].reshape(-1, 2, 3), feet=t[:, 12:18].reshape(-1, 2, 3))

    def prop_track(self) -> PropTrack:
        t = self._table()
        return PropTrack(position=t[:, 18:21], support_force=t[:, 21], target_force=t[:, 22], max_force=t[:, 23],
                         robot_weight=self.robot_weight)


def clip_body_track(clip: MotionClip) -> BodyTrack:
    """The reference's body track (pelvis, torso tilt, wrists, feet) from a clip's body poses."""
    names = list(clip.body_names)
    missing = [n for n in (g1.ROOT_BODY, TORSO_BODY, *WRIST_BODIES, *g1.FOOT_BODIES) if n not in names]
    if missing:
        raise ValueError(f"clip {clip.name!r} lacks the bodies {missing}")
    at = lambda name: clip.body_pos_w[:, names.index(name)]  # noqa: E731
    return BodyTrack(
        time=np.arange(clip.num_frames) / clip.fps, pelvis=at(g1.ROOT_BODY), heading=rot.yaw_of(clip.root_quat),
        tilt=tilt_of(clip.body_quat_w[:, names.index(TORSO_BODY)]),
        wrists=np.stack([at(n) for n in WRIST_BODIES], axis=1), feet=np.stack([at(n) for n in g1.FOOT_BODIES], axis=1))
