"""Domain randomization of physical parameters, sampled per environment at reset."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from zerowbc_envs.robots.g1 import scale_pd_gains
from zerowbc_envs.tasks.tracking.config import DomainRandomizationConfig

TORSO_BODY = "torso_link"


@dataclass(frozen=True)
class PhysicsParams:
    friction: float
    torso_added_mass: float
    torso_com_offset: np.ndarray  # (3,)
    kp_scale: np.ndarray  # (nu,)
    kd_scale: np.ndarray  # (nu,)

    def vector(self) -> np.ndarray:
        """The 7 numbers the privileged critic sees."""
        return np.concatenate(([self.friction, self.torso_added_mass], self.torso_com_offset,
                               [self.kp_scale.mean(), self.kd_scale.mean()]))


def nominal_params(base_model: mujoco.MjModel) -> PhysicsParams:
    floor = mujoco.mj_name2id(base_model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    return PhysicsParams(
        friction=float(base_model.geom_friction[floor, 0]) if floor >= 0 else 1.0,
        torso_added_mass=0.0, torso_com_offset=np.zeros(3),
        kp_scale=np.ones(base_model.nu), kd_scale=np.ones(base_model.nu),
    )


def sample_params(rng: np.random.Generator, config: DomainRandomizationConfig, nu: int) -> PhysicsParams:
    return PhysicsParams(
        friction=float(rng.uniform(*config.friction)),
        torso_added_mass=float(rng.uniform(*config.torso_added_mass)),
        torso_com_offset=rng.uniform(-1.0, 1.0, 3) * np.asarray(config.torso_com_offset),
        kp_scale=rng.uniform(*config.kp_scale, size=nu),
        kd_scale=rng.uniform(*config.kd_scale, size=nu),
    )


def apply_params(model: mujoco.MjModel, base_model: mujoco.MjModel, params: PhysicsParams) -> None:
    """Write ``params`` into ``model`` (a private copy of ``base_model``), starting from the nominal values."""
    torso = mujoco.mj_name2id(base_model, mujoco.mjtObj.mjOBJ_BODY, TORSO_BODY)
    model.geom_friction[:, 0] = params.friction
    model.body_mass[torso] = base_model.body_mass[torso] + params.torso_added_mass
    model.body_ipos[torso] = base_model.body_ipos[torso] + params.torso_com_offset
    model.actuator_gainprm[:] = base_model.actuator_gainprm
    model.actuator_biasprm[:] = base_model.actuator_biasprm
    scale_pd_gains(model, params.kp_scale, params.kd_scale)


def sample_push(rng: np.random.Generator, config: DomainRandomizationConfig) -> np.ndarray:
    """A root velocity kick (6,): world linear (3) and body angular (3)."""
    return np.concatenate((rng.uniform(-1, 1, 3) * np.asarray(config.push_lin_vel),
                           rng.uniform(-1, 1, 3) * np.asarray(config.push_ang_vel)))


def sample_push_interval(rng: np.random.Generator, config: DomainRandomizationConfig, control_dt: float) -> int:
    return max(1, int(round(rng.uniform(*config.push_interval_s) / control_dt)))
