"""Hand-written controllers that need no learning: a home-holding PD and an open-loop jump.

They show what the robot can do (docs/robot.md), and the tests use them as known inputs.
"""

from __future__ import annotations

import numpy as np

from locust_mjx import constants as C

HOLD_KP = np.array([4.0] * 8 + [8.0])  # action units per rad
HOLD_KD = np.array([0.05] * 8 + [0.1])  # action units per rad/s

JUMP_PUSH_S = 0.06  # femur at full torque for this long
JUMP_TUCK = -0.4  # then pulls the hind legs back in, for the flight


def actuated_qpos_adr(model) -> np.ndarray:
    return np.array([model.jnt_qposadr[model.joint(j).id] for j in C.ACTUATED_JOINTS])


def actuated_dof_adr(model) -> np.ndarray:
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in C.ACTUATED_JOINTS])


def hold_action(q: np.ndarray, qd: np.ndarray, q_home: np.ndarray) -> np.ndarray:
    """PD toward the home angles of the 9 actuated joints, in normalised action units."""
    return np.clip(HOLD_KP * (q_home - q) - HOLD_KD * qd, -1.0, 1.0)


def jump_action(t: float) -> np.ndarray:
    """Open-loop jump: hind legs at full torque for ``JUMP_PUSH_S``, then tucked; forelimbs idle."""
    action = np.zeros(C.NUM_ACTUATORS)
    action[C.HIND_ACTUATOR_ID] = 1.0 if t < JUMP_PUSH_S else JUMP_TUCK
    return action


def feet_down(model, data) -> bool:
    """True while any robot geom touches the world (floor or obstacle)."""
    for i in range(data.ncon):
        c = data.contact[i]
        if model.body_rootid[model.geom_bodyid[c.geom1]] != model.body_rootid[
                model.geom_bodyid[c.geom2]]:
            return True
    return False


SETTLE_S = 0.2  # the robot first settles on its feet under the hold PD
MIN_FLIGHT_S = 0.01  # contact-free this long counts as flight (feet flicker at push-off)


def run_scripted_jump(model, data, duration: float = 1.5) -> dict:
    """Settle in ``home``, play :func:`jump_action` in CPU MuJoCo, and measure the jump.

    Returns the torso x at the first touch-down after a flight (``distance``), the flight time,
    the apex height, the peak total actuator power |tau * omega| (W) and the largest loop-closure
    residual (m) over the whole run.
    """
    import mujoco  # noqa: PLC0415

    from locust_mjx.robot import loop_residuals  # noqa: PLC0415

    mujoco.mj_resetDataKeyframe(model, data, model.key(C.HOME_KEY).id)
    qa, da = actuated_qpos_adr(model), actuated_dof_adr(model)
    q_home = data.qpos[qa].copy()
    while data.time < SETTLE_S:
        data.ctrl[:] = hold_action(data.qpos[qa], data.qvel[da], q_home)
        mujoco.mj_step(model, data)
    start_x, t0 = float(data.qpos[0]), data.time
    airborne_at = landed = clear_since = None
    peak_power = max_residual = apex = 0.0
    while data.time < t0 + duration:
        data.ctrl[:] = jump_action(data.time - t0)
        mujoco.mj_step(model, data)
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
            "max_loop_residual": max_residual}
