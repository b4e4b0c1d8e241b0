"""Offscreen pictures of the robot and scenes with ``mujoco.Renderer``.

Headless machines need ``MUJOCO_GL=egl`` (or ``osmesa``) set before ``mujoco`` is first imported;
importing ``locust_mjx`` first sets EGL when there is no display and ``MUJOCO_GL`` is unset.
"""

from __future__ import annotations

import mujoco
import numpy as np


def free_camera(lookat, distance, azimuth, elevation) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def render(model, data, camera, width=640, height=480) -> np.ndarray:
    """One RGB frame (height, width, 3) of ``data`` seen from ``camera`` (name or MjvCamera)."""
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera=camera)
        return renderer.render().copy()


def render_sequence(model, qpos_seq, camera, width=480, height=320, mocap_pos=None):
    """Frames for a sequence of ``qpos`` (the robot's motion replayed kinematically)."""
    data = mujoco.MjData(model)
    if mocap_pos is not None:
        data.mocap_pos[:] = mocap_pos
    frames = []
    with mujoco.Renderer(model, height, width) as renderer:
        for qpos in qpos_seq:
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            frames.append(renderer.render().copy())
    return frames


def view_sequence(model, qpos_seq, mocap_pos, dt: float) -> None:
    """Replay a motion in the interactive viewer (a display is needed)."""
    import time

    import mujoco.viewer

    data = mujoco.MjData(model)
    data.mocap_pos[:] = mocap_pos
    with mujoco.viewer.launch_passive(model, data) as viewer:
        for qpos in qpos_seq:
            if not viewer.is_running():
                break
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            viewer.sync()
            time.sleep(dt)
