"""Joint and body orders of the G1 in the field's simulators, and telling them apart from a file.

Two orders occur in public G1 motion files:

- ``unitree``: Unitree's (and MuJoCo's) order, the depth-first order of the kinematic tree
  (left leg, right leg, waist, left arm, right arm). mjlab and unitree_mujoco write it.
- ``isaaclab``: Isaac Lab's order. PhysX articulations list links breadth-first, so joints come
  level by level of the tree, left before right (left_hip_pitch, right_hip_pitch, waist_yaw,
  left_hip_roll, ...). BeyondMimic's ``csv_to_npz`` writes joints and bodies in it, without names.

Both are derived here from the link table rather than typed in, so they cannot drift from the
model. :func:`detect_joint_order` runs forward kinematics for each order and compares it with a
file's stored body positions.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.motion.clip import MotionFormatError
from zerowbc_envs.motion.kinematics import body_ids, body_states, default_model, generalized_coordinates
from zerowbc_envs.robots.g1_data import JOINT_NAMES, LINKS

# A stored body position that agrees with our kinematics to this (m) matches; float32 storage and
# the small differences between published models stay well below it, a wrong order far above.
MATCH_TOLERANCE_M = 0.01
# Frames compared (evenly spaced): enough to see every joint move, cheap on long clips.
_CHECK_FRAMES = 24


def _breadth_first_links() -> list[str]:
    children: dict[str, list[str]] = {}
    for link in LINKS:
        children.setdefault(link.parent, []).append(link.name)
    order, queue = [], deque(children["world"])
    while queue:
        name = queue.popleft()
        order.append(name)
        queue.extend(children.get(name, []))
    return order


def _depth_first_links() -> list[str]:
    return [link.name for link in LINKS]  # the table lists the tree depth-first, as MuJoCo compiles it


_JOINT_OF = {link.name: link.joint.name for link in LINKS if link.joint is not None}
ISAACLAB_BODY_NAMES: tuple[str, ...] = tuple(_breadth_first_links())
ISAACLAB_JOINT_NAMES: tuple[str, ...] = tuple(_JOINT_OF[b] for b in ISAACLAB_BODY_NAMES if b in _JOINT_OF)
UNITREE_BODY_NAMES: tuple[str, ...] = tuple(_depth_first_links())

JOINT_ORDERS: dict[str, tuple[str, ...]] = {"unitree": JOINT_NAMES, "isaaclab": ISAACLAB_JOINT_NAMES}
BODY_ORDERS: dict[str, tuple[str, ...]] = {"unitree": UNITREE_BODY_NAMES, "isaaclab": ISAACLAB_BODY_NAMES}


def check_order_name(order: str) -> str:
    if order not in JOINT_ORDERS:
        raise MotionFormatError(f"unknown joint order {order!r}; expected one of {sorted(JOINT_ORDERS)}")
    return order


@dataclass(frozen=True)
class OrderMatch:
    """The detected order and the residual (m) of every order tried."""

    order: str | None
    residuals: dict[str, float]

    def describe(self) -> str:
        return ", ".join(f"{name} {value * 1000:.1f} mm" for name, value in self.residuals.items())


def _fk_positions(joint_pos: np.ndarray, root_pos: np.ndarray, root_quat: np.ndarray, bodies: tuple[str, ...],
                  model: mujoco.MjModel) -> np.ndarray:
    zeros = np.zeros((len(joint_pos), 3))
    qpos, qvel = generalized_coordinates(model, joint_pos, root_pos, root_quat, np.zeros_like(joint_pos),
                                         zeros, zeros)
    return body_states(model, qpos, qvel, body_ids(model, bodies)).pos_w


def _residual(fk: np.ndarray, stored: np.ndarray, stored_names: list[str] | None, bodies: tuple[str, ...]) -> float:
    """Largest per-frame RMS distance between stored bodies and the order's kinematics.

    Stored bodies are paired by name when the file names them, by position in the order's body
    list when the counts agree, and otherwise each to its nearest computed body (robust to
    simulators that add or merge fixed links).
    """
    if stored_names is not None:
        index = {name: i for i, name in enumerate(bodies)}
        pairs = [(j, index[name]) for j, name in enumerate(stored_names) if name in index]
        dist = np.linalg.norm(stored[:, [j for j, _ in pairs]] - fk[:, [i for _, i in pairs]], axis=-1)
    elif stored.shape[1] == len(bodies):
        dist = np.linalg.norm(stored - fk, axis=-1)
    else:
        dist = np.linalg.norm(stored[:, :, None] - fk[:, None], axis=-1).min(axis=-1)
        dist = np.sort(dist, axis=-1)[:, : max(1, int(0.9 * dist.shape[1]))]  # extra links have no partner
    return float(np.sqrt((dist**2).mean(axis=-1)).max())


def detect_joint_order(joint_pos: np.ndarray, root_pos: np.ndarray, root_quat: np.ndarray,
                       body_pos_w: np.ndarray, body_names: list[str] | None = None,
                       model: mujoco.MjModel | None = None) -> OrderMatch:
    """Which order makes ``joint_pos`` (T, 29) reproduce ``body_pos_w`` (T, Nb, 3).

    Tries every order of :data:`JOINT_ORDERS`; ``order`` is the best one within
    :data:`MATCH_TOLERANCE_M`, or None. Unitree wins ties (a near-static clip fits both).
    """
    model = default_model() if model is None else model
    frames = np.unique(np.linspace(0, len(joint_pos) - 1, min(_CHECK_FRAMES, len(joint_pos))).astype(int))
    residuals = {}
    for order, names in JOINT_ORDERS.items():
        as_unitree = np.asarray(joint_pos)[frames][:, [names.index(n) for n in JOINT_NAMES]]
        bodies = BODY_ORDERS[order]
        fk = _fk_positions(as_unitree, root_pos[frames], root_quat[frames], bodies, model)
        residuals[order] = _residual(fk, np.asarray(body_pos_w)[frames], body_names, bodies)
    best = min(residuals, key=lambda o: (residuals[o], o != "unitree"))
    return OrderMatch(best if residuals[best] <= MATCH_TOLERANCE_M else None, residuals)


def to_unitree_order(joint_values: np.ndarray, order: str) -> np.ndarray:
    """Reorder the last axis from ``order`` into Unitree's."""
    names = JOINT_ORDERS[check_order_name(order)]
    return np.asarray(joint_values)[..., [names.index(n) for n in JOINT_NAMES]]
