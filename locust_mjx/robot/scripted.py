"""Hand-written controllers that need no learning: a home-holding PD and a scripted jump.

They show what the robot can do (docs/robot.md), and the tests use them as known inputs.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from locust_mjx import constants as C
from locust_mjx.robot.model import loop_residuals, total_mass

HOLD_KP = np.array([4.0] * 8 + [8.0])  # action units per rad
# Damping gains stay well under 2 * inertia / timestep (about 0.1 here): an explicit PD on these
# light joints with more damping than that oscillates step to step.
HOLD_KD = np.array([0.02] * 8 + [0.02])  # action units per rad/s

JUMP_PUSH_S = 0.08  # the femur pushes for this long
JUMP_TUCK = -0.4  # then pulls the hind legs back in, for the flight
POWER_PER_GRAM = 0.4  # W/g: the motor power a robot of this kind carries


def actuated_qpos_adr(model) -> np.ndarray:
    return np.array([model.jnt_qposadr[model.joint(j).id] for j in C.ACTUATED_JOINTS])


def actuated_dof_adr(model) -> np.ndarray:
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in C.ACTUATED_JOINTS])


def hold_action(q: np.ndarray, qd: np.ndarray, q_home: np.ndarray, xp=np) -> np.ndarray:
    """PD toward the home angles of the 9 actuated joints, in normalised action units (NumPy,
    or ``xp=jax.numpy`` inside the MJX env)."""
    return xp.clip(HOLD_KP * (q_home - q) - HOLD_KD * qd, -1.0, 1.0)


def jump_action(t: float, femur_speed: float, max_torque: float, max_power: float) -> np.ndarray:
    """Scripted jump: the femur pushes for ``JUMP_PUSH_S`` at full torque, capped so that its
    power stays under ``max_power`` (a motor's torque-speed limit), then tucks; forelimbs idle."""
    action = np.zeros(C.NUM_ACTUATORS)
    if t < JUMP_PUSH_S:
        action[C.HIND_ACTUATOR_ID] = min(1.0, max_power / (max_torque * max(abs(femur_speed), 1e-6)))
    else:
        action[C.HIND_ACTUATOR_ID] = JUMP_TUCK
    return action


def feet_down(model, data) -> bool:
    """True while any robot geom touches the world (floor or obstacle)."""
    for i in range(data.ncon):
        c = data.contact[i]
        if model.body_rootid[model.geom_bodyid[c.geom1]] != model.body_rootid[
                model.geom_bodyid[c.geom2]]:
            return True
    return False


def _step_or_raise(model, data) -> None:
    """mj_step, but stop at a divergence instead of MuJoCo's silent reset to qpos0."""
    mujoco.mj_step(model, data)
    if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
        raise FloatingPointError(f"the simulation diverged at t = {data.time:.4f} s")


SETTLE_S = 0.2  # the robot first settles on its feet under the hold PD
MIN_FLIGHT_S = 0.01  # contact-free this long counts as flight (feet flicker at push-off)


def run_scripted_jump(model, data, duration: float = 1.5,
                      on_step: Callable[[mujoco.MjData], None] | None = None) -> dict:
    """Settle in ``home``, play :func:`jump_action` in CPU MuJoCo, and measure the jump.

    The femur's power is capped at ``POWER_PER_GRAM`` times the robot's mass. Returns the torso
    x travelled at the first touch-down after a flight (``distance``), the flight time,
    the apex height, the peak total actuator power |tau * omega| (W) and the largest loop-closure
    residual (m) over the whole run, and the number of settling steps before the push
    (``settle_steps``). ``on_step`` sees the data after every physics step (the
    settling ones too), e.g. to record the controls for a replay elsewhere.
    """
    mujoco.mj_resetDataKeyframe(model, data, model.key(C.HOME_KEY).id)
    qa, da = actuated_qpos_adr(model), actuated_dof_adr(model)
    q_home = data.qpos[qa].copy()
    settle_steps = 0
    while data.time < SETTLE_S:
        settle_steps += 1
        data.ctrl[:] = hold_action(data.qpos[qa], data.qvel[da], q_home)
        _step_or_raise(model, data)
        if on_step is not None:
            on_step(data)
    start_x, t0 = float(data.qpos[0]), data.time
    max_torque = float(model.actuator_gear[C.HIND_ACTUATOR_ID, 0])
    max_power = POWER_PER_GRAM * total_mass(model) * 1e3
    airborne_at = landed = clear_since = None
    peak_power = max_residual = apex = 0.0
    while data.time < t0 + duration:
        data.ctrl[:] = jump_action(data.time - t0, data.qvel[da[-1]], max_torque, max_power)
        _step_or_raise(model, data)
        if on_step is not None:
            on_step(data)
        peak_power = max(peak_power, float(np.abs(data.actuator_force * data.actuator_velocity).sum()))
        max_residual = max(max_residual, float(loop_residuals(model, data).max()))
        apex = max(apex, float(data.qpos[2]))
        down = feet_down(model, data)
        clear_since = None if down else (data.time if clear_since is None else clear_since)
        if airborne_at is None and clear_since is not None and data.time - clear_since > MIN_FLIGHT_S:
            airborne_at = clear_since
        elif airborne_at is not None and landed is None and down:
            landed = (data.time, float(data.qpos[0]) - start_x)
    if landed is None:
        raise RuntimeError("the scripted jump never landed within the duration")
    return {"distance": landed[1], "takeoff_time": airborne_at - t0,
            "flight_time": landed[0] - airborne_at, "apex": apex, "peak_power": peak_power,
            "max_loop_residual": max_residual, "settle_steps": settle_steps}
