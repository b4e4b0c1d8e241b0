"""Domain randomisation of the robot's physics: one draw per episode, applied to the model.

:func:`draw` takes an episode's factors from :class:`~locust_mjx.env.config.PhysicsRanges` (JAX, on
device); :func:`apply_mjx` gives the MJX model of one env (under ``vmap`` the changed fields
become batched, as the obstacle's size does), and :func:`apply_cpu` writes the same factors into
the CPU twin's ``MjModel`` from its nominal values. Derived quantities that MuJoCo computes once
at compile time from the nominal model (``dof_invweight0``, ``body_subtreemass``) are left as
they are on both sides, so MJX and the twin see the same dynamics for the same draw.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from locust_mjx import constants as C
from locust_mjx.env.config import PhysicsRanges

FACTORS = ("mass", "friction", "motor", "damping", "armature")


def draw(key, ranges: PhysicsRanges) -> dict:
    """An episode's factors (JAX scalars): each of :data:`FACTORS` uniform in its range, and
    ``latency`` (int32 control steps) uniform over its integers."""
    keys = jax.random.split(key, len(FACTORS) + 1)
    spans = (ranges.mass_scale, ranges.friction, ranges.motor_scale, ranges.damping_scale,
             ranges.armature_scale)
    out = {name: jax.random.uniform(k, (), minval=lo, maxval=hi)
           for name, k, (lo, hi) in zip(FACTORS, keys[:-1], spans, strict=True)}
    lo, hi = ranges.latency_steps
    out["latency"] = jax.random.randint(keys[-1], (), lo, hi + 1, dtype=jnp.int32)
    return out


@dataclass(frozen=True)
class Nominal:
    """The model fields randomisation changes, as compiled, and which entries it changes."""

    robot_bodies: np.ndarray  # every body of the robot (the torso's tree)
    motor_dofs: np.ndarray  # the actuated joints' dofs
    contact_geoms: np.ndarray  # every geom that collides: robot, floor, obstacle
    body_mass: np.ndarray
    body_inertia: np.ndarray
    geom_friction: np.ndarray
    actuator_gear: np.ndarray
    dof_damping: np.ndarray
    dof_armature: np.ndarray

    @classmethod
    def of(cls, m: mujoco.MjModel) -> Nominal:
        torso = m.body(C.TORSO).id
        bodies = np.flatnonzero(m.body_rootid == torso)
        geoms = np.flatnonzero((m.geom_contype != 0) | (m.geom_conaffinity != 0))
        dofs = np.array([m.jnt_dofadr[m.joint(j).id] for j in C.ACTUATED_JOINTS])
        return cls(bodies, dofs, geoms, m.body_mass.copy(), m.body_inertia.copy(),
                   m.geom_friction.copy(), m.actuator_gear.copy(), m.dof_damping.copy(),
                   m.dof_armature.copy())

    def fields(self, p: dict) -> dict:
        """The changed model fields for factors ``p`` (numbers or JAX scalars); static masks
        pick the entries, so that one expression serves the CPU twin and MJX."""
        body = np.zeros(len(self.body_mass))
        body[self.robot_bodies] = 1.0
        slide = np.zeros_like(self.geom_friction)
        slide[self.contact_geoms, 0] = 1.0
        motor = np.zeros(len(self.dof_damping))
        motor[self.motor_dofs] = 1.0
        mass = 1.0 + body * (p["mass"] - 1.0)
        return {"body_mass": self.body_mass * mass,
                "body_inertia": self.body_inertia * mass[:, None],
                "geom_friction": self.geom_friction * (1.0 - slide) + slide * p["friction"],
                "actuator_gear": self.actuator_gear * p["motor"],
                # the motors' own damping and rotor inertia: the passive joints' are numerical
                # regularisers of the light links (1 ms Euler is stable with them, not with 20%
                # less armature or more explicit damping there)
                "dof_damping": self.dof_damping * (1.0 + motor * (p["damping"] - 1.0)),
                "dof_armature": self.dof_armature * (1.0 + motor * (p["armature"] - 1.0))}


def apply_mjx(mjx_model, nominal: Nominal, p: dict):
    """The MJX model of one env with factors ``p``."""
    return mjx_model.replace(**{k: v.astype(getattr(mjx_model, k).dtype)
                                for k, v in nominal.fields(p).items()})


def apply_cpu(model: mujoco.MjModel, nominal: Nominal, p: dict) -> None:
    """Write factors ``p`` (numbers) into the CPU twin's model, in place."""
    for name, value in nominal.fields({k: float(v) for k, v in p.items()}).items():
        getattr(model, name)[:] = value


def delayed(action, info: dict, xp):
    """What the motors get from the policy's (clipped) ``action`` under the episode's latency:
    the action of the step before, held in ``info['pending']``, where the latency is 1."""
    if "physics" not in info:
        return action
    return xp.where(xp.asarray(info["physics"]["latency"])[..., None] > 0, info["pending"], action)
