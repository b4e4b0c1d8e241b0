"""Scenes in CPU MuJoCo: each task type builds, and the robot rests in home on flat and platform."""

import mujoco
import numpy as np
import pytest

from locust_mjx import constants as C
from locust_mjx.env import scene
from locust_mjx.robot import scripted

TASKS = {  # type, distance, height, depth, obstacle_x
    "flat": (scene.FLAT, 0.5, 0.0, 0.06, 0.2),
    "over": (scene.OVER, 0.5, 0.08, 0.06, 0.2),
    "down": (scene.DOWN, 0.5, 0.10, 0.06, 0.2),
    "up": (scene.UP, 0.6, 0.06, 0.06, 0.3),
}


def settle(kind, seconds=1.0):
    model = scene.load_model()
    data = mujoco.MjData(model)
    lay = scene.layout(*TASKS[kind])
    scene.apply_layout_cpu(model, data, lay, scene.max_box_half(model))
    data.qpos[:] = scene.home_qpos(model, float(lay.start_z))
    mujoco.mj_forward(model, data)
    qa, da = scripted.actuated_qpos_adr(model), scripted.actuated_dof_adr(model)
    q_home, start = data.qpos[qa].copy(), data.qpos[:7].copy()
    while data.time < seconds:
        data.ctrl[:] = scripted.hold_action(data.qpos[qa], data.qvel[da], q_home)
        mujoco.mj_step(model, data)
    return model, data, lay, start


@pytest.mark.parametrize("kind", ["flat", "down"])
def test_rests_stably_in_home(kind):
    _, data, _, start = settle(kind)
    assert np.linalg.norm(data.qpos[:3] - start[:3]) < 0.005
    angle = 2 * np.arccos(min(1.0, abs(float(np.dot(data.qpos[3:7], start[3:7])))))
    assert np.degrees(angle) < 3.0
    assert np.linalg.norm(data.qvel[:6]) < 0.01


@pytest.mark.parametrize("kind", list(TASKS))
def test_each_scene_builds(kind):
    model, data, lay, _ = settle(kind, seconds=0.0)
    box = model.geom(C.OBSTACLE_GEOM).id
    obstacle, target = scene.mocap_ids(model)
    np.testing.assert_allclose(data.mocap_pos[target], lay.target_pos)
    top = data.mocap_pos[obstacle][2] + model.geom_size[box][2]
    if kind == "flat":
        assert top < 0
    else:
        assert top == pytest.approx(TASKS[kind][2])
    if kind == "over":  # box between start and target
        assert 0 < data.mocap_pos[obstacle][0] < lay.target_pos[0]
    if kind == "down":  # platform edge just ahead of the front feet, target on the floor
        edge = data.mocap_pos[obstacle][0] + model.geom_size[box][0]
        front_feet = max(data.site(s).xpos[0] for s in C.FORE_FOOT_SITES)
        assert edge == pytest.approx(scene.DOWN_EDGE_X) and front_feet < edge
        assert lay.target_pos[2] == 0
    if kind == "up":  # near edge 30 cm ahead, the platform holds the target
        near = data.mocap_pos[obstacle][0] - model.geom_size[box][0]
        far = data.mocap_pos[obstacle][0] + model.geom_size[box][0]
        assert near == pytest.approx(0.3) and far > 0.75 and lay.target_pos[2] == 0.06


def test_box_larger_than_compiled_is_refused():
    model = scene.load_model()
    lay = scene.layout(scene.OVER, 0.5, 0.5, 0.06, 0.2)
    with pytest.raises(ValueError, match="exceed the compiled maximum"):
        scene.apply_layout_cpu(model, mujoco.MjData(model), lay, scene.max_box_half(model))
