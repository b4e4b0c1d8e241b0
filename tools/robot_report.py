"""Measure the robot for docs/robot.md: size, mass, torques, foot-path straightness, loop
closure, the scripted jump, a timestep study and the same jump at other frictions. Run:
``python tools/robot_report.py``."""

from __future__ import annotations

import json

import mujoco
import numpy as np

from locust_mjx import constants as C
from locust_mjx.env import physics, scene
from locust_mjx.robot import model as robot
from locust_mjx.robot import scripted
from locust_mjx.robot.design import DESIGN, design_leg
from locust_mjx.robot.linkage import solve, straightness


def jump_at_timestep(dt: float) -> dict:
    model = scene.load_model()
    model.opt.timestep = dt
    # refsafe keeps constraint time constants >= 2 dt; keep them at 2 dt as in the XML
    model.eq_solref[:, 0] = max(2 * dt, 0.002)
    model.jnt_solref[:, 0] = np.where(model.jnt_limited, max(2 * dt, 0.002), model.jnt_solref[:, 0])
    try:
        return scripted.run_scripted_jump(model, mujoco.MjData(model))
    except FloatingPointError as err:
        return {"diverged": str(err)}


def jump_at_friction(mu: float) -> dict:
    """The scripted jump with every contact's sliding friction at ``mu``, set by the physics
    randomisation's own code (``env.physics``), the other factors nominal."""
    model = scene.load_model()
    factors = {name: 1.0 for name in physics.FACTORS} | {"friction": mu}
    physics.apply_cpu(model, physics.Nominal.of(model), factors)
    jump = scripted.run_scripted_jump(model, mujoco.MjData(model))
    return {k: round(jump[k], 4) for k in ("distance", "apex", "flight_time")}


def link_lengths_mm() -> dict:
    """Pivot-to-pivot lengths of the six-bar at the crouch, from the design geometry."""
    pts = {k: v[0] for k, v in solve(design_leg(), np.array([DESIGN["theta0"]])).items()}
    pairs = {"femur F-A": "FA", "extensor A-B": "AB", "extensor A-C": "AC", "extensor B-C": "BC",
             "flexor O4-B": ("O4", "B"), "tibia C-D": "CD", "tibia C-E (foot)": "CE",
             "coxa O6-D": ("O6", "D"), "torso F-O4": ("F", "O4"), "torso F-O6": ("F", "O6")}
    return {name: round(float(np.linalg.norm(pts[a] - pts[b])) * 1e3, 1)
            for name, (a, b) in pairs.items()}


def main():
    model = scene.load_model()
    sweep = robot.sweep_femur()
    path = sweep.foot[:, [0, 2]]
    chord = path[-1] - path[0]
    report = {
        "size_m": robot.overall_size(model, model.key(C.HOME_KEY).qpos).round(4).tolist(),
        "mass_kg": round(robot.total_mass(model), 4),
        "torque_limits_Nm": {n: float(model.actuator_gear[i, 0]) for i, n in enumerate(C.ACTUATORS)},
        "femur_range_rad": sweep.femur_range,
        "foot_stroke_m": round(float(np.linalg.norm(chord)), 4),
        "foot_chord_angle_deg": round(float(np.degrees(np.arctan2(chord[1], chord[0]))), 1),
        "straightness": round(straightness(path), 5),
        "design_straightness": round(DESIGN["straightness"], 5),
        "links_mm": link_lengths_mm(),
        "sweep_max_loop_residual_m": float(sweep.loop_residual.max()),
        "scripted_jump": scripted.run_scripted_jump(model, mujoco.MjData(model)),
        "timestep_study": {str(dt): jump_at_timestep(dt) for dt in (0.0005, 0.001, 0.002)},
        # the ends of the training range and nominal (docs/robustness.md)
        "friction_study": {str(mu): jump_at_friction(mu) for mu in (0.5, 0.7, 0.9, 1.4)},
    }
    report["peak_power_W_per_g"] = report["scripted_jump"]["peak_power"] / (report["mass_kg"] * 1e3)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
