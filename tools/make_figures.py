"""Render the README/doc pictures: the robot in ``home`` and a strip of the hind linkage from
crouch to extension. Run: ``python tools/make_figures.py`` (headless, EGL)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering

from pathlib import Path  # noqa: E402

import imageio.v3 as iio  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from locust_mjx import constants as C  # noqa: E402
from locust_mjx.env import scene  # noqa: E402
from locust_mjx.robot import model as robot
from locust_mjx.robot import render

OUT = Path(__file__).resolve().parents[1] / "docs" / "img"


def robot_picture(model):
    data = mujoco.MjData(model)
    data.qpos[:] = scene.home_qpos(model)
    data.mocap_pos[model.body(C.TARGET_BODY).mocapid[0]] = (5, 0, -1)  # out of the picture
    mujoco.mj_forward(model, data)
    cam = render.free_camera((0.0, 0.0, 0.04), 0.42, 135, -20)
    return render.render(model, data, cam, 800, 520)


def linkage_strip(model, n=5):
    """The left hind leg at n femur angles, seen from the left side, torso held still."""
    sweep = robot.sweep_femur()
    idx = [int(np.argmin(np.abs(sweep.femur - q))) for q in np.linspace(*sweep.femur_range, n)]
    m = scene.load_model()
    m.opt.gravity[:] = 0
    m.geom_rgba[m.geom(C.FLOOR_GEOM).id, 3] = 0  # no floor in the side views
    d = mujoco.MjData(m)
    frames = []
    for i in idx:
        mujoco.mj_resetDataKeyframe(m, d, m.key(C.HOME_KEY).id)
        goal = sweep.femur[i]
        qadr = m.jnt_qposadr[m.joint(C.FEMUR).id]
        for _ in range(600):  # hold the torso still and let the loops close at this angle
            d.qpos[:7] = m.key(C.HOME_KEY).qpos[:7]
            d.qvel[:6] = 0
            d.ctrl[C.HIND_ACTUATOR_ID] = np.clip(20 * (goal - d.qpos[qadr]) - 0.02 * d.qvel[
                m.jnt_dofadr[m.joint(C.FEMUR).id]], -1, 1)
            mujoco.mj_step(m, d)
        cam = render.free_camera(d.xpos[m.body(C.TORSO).id] + (-0.04, 0, -0.04), 0.33, 90, 0)
        frames.append(render.render(m, d, cam, 300, 340))
    return np.concatenate(frames, axis=1)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    model = scene.load_model()
    iio.imwrite(OUT / "robot.png", robot_picture(model))
    iio.imwrite(OUT / "hindleg_strip.png", linkage_strip(model))
    print("wrote", OUT / "robot.png", OUT / "hindleg_strip.png")


if __name__ == "__main__":
    main()
