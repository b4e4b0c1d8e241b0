"""The robot model in CPU MuJoCo: structure, size, mass, the six-bar and the scripted jump."""

import mujoco
import numpy as np
import pytest

from locust_mjx import constants as C
from locust_mjx.env import scene
from locust_mjx.robot import model as robot
from locust_mjx.robot import scripted
from locust_mjx.robot.linkage import straightness

TARGET_SIZE = np.array([0.177, 0.079, 0.082])


@pytest.fixture(scope="module")
def model():
    return scene.load_model()


@pytest.fixture(scope="module")
def jump(model):
    return scripted.run_scripted_jump(model, mujoco.MjData(model))


def test_robot_alone_and_scene_load():
    alone = robot.load_robot()
    assert alone.nu == 9
    assert alone.body(C.TORSO).id == 1


def test_actuators_in_documented_order(model):
    names = [model.actuator(i).name for i in range(model.nu)]
    assert names == list(C.ACTUATORS)
    for i, joint in enumerate(C.ACTUATED_JOINTS):
        assert model.actuator_trnid[i, 0] == model.joint(joint).id
        assert model.jnt_type[model.joint(joint).id] == mujoco.mjtJoint.mjJNT_HINGE
    assert np.all(model.actuator_ctrlrange == [-1.0, 1.0])


def test_every_constant_name_exists(model):
    for body in (C.TORSO, *C.HIND_BODIES, C.OBSTACLE_BODY, C.TARGET_BODY):
        model.body(body)
    for joint in (*C.HIND_PASSIVE_JOINTS, *C.TARSUS_JOINTS):
        assert model.jnt_type[model.joint(joint).id] == mujoco.mjtJoint.mjJNT_HINGE
    for site in (*C.FOOT_SITES, C.IMU_SITE):
        model.site(site)
    for geom in (*C.FOOT_GEOMS, C.TORSO_GEOM, C.FLOOR_GEOM, C.OBSTACLE_GEOM):
        model.geom(geom)


def test_loops_are_connect_equalities(model):
    assert model.neq == len(C.LOOP_EQUALITIES) == 4
    for name in C.LOOP_EQUALITIES:
        assert model.eq_type[model.equality(name).id] == mujoco.mjtEq.mjEQ_CONNECT
    # six links per hind leg (torso, femur, extensor, flexor, tibia, coxa) plus the tarsus, and
    # one actuated hinge for both legs
    hind_actuated = [j for j in C.ACTUATED_JOINTS if j in C.HIND_BODIES]
    assert hind_actuated == [C.FEMUR]
    assert len(C.HIND_PASSIVE_JOINTS) == 8  # 4 tree hinges per side, + 2 connects = 6 passive


def test_overall_size_within_5_percent(model):
    size = robot.overall_size(model, model.key(C.HOME_KEY).qpos)
    np.testing.assert_allclose(size, TARGET_SIZE, rtol=0.05)


def test_mass_is_realistic(model):
    assert 0.100 <= robot.total_mass(model) <= 0.300
    # every body with mass has a positive-definite inertia
    massive = model.body_mass > 0
    assert np.all(model.body_inertia[massive] > 0)


def test_every_link_collides_with_the_world_but_not_with_the_robot(model):
    robot_geoms = robot.robot_geom_ids(model)
    colliders = [g for g in robot_geoms if model.geom_contype[g]]
    # every body of the robot has a geom that collides
    assert {int(model.geom_bodyid[g]) for g in colliders} == {
        int(model.geom_bodyid[g]) for g in robot_geoms}
    for g in colliders:
        assert mujoco.mjtGeom(model.geom_type[g]) in (mujoco.mjtGeom.mjGEOM_SPHERE,
                                                      mujoco.mjtGeom.mjGEOM_CAPSULE,
                                                      mujoco.mjtGeom.mjGEOM_BOX)
    # MuJoCo's filter: a pair collides if either's contype meets the other's conaffinity
    def pair(a, b):
        return bool(model.geom_contype[a] & model.geom_conaffinity[b]
                    or model.geom_contype[b] & model.geom_conaffinity[a])

    assert not any(pair(a, b) for a in robot_geoms for b in robot_geoms)
    for world in (C.FLOOR_GEOM, C.OBSTACLE_GEOM):
        assert all(pair(g, model.geom(world).id) for g in colliders)


def test_every_contact_has_friction_the_links_the_larger(model):
    """MuJoCo gives a contact the larger condim and friction of its two geoms (equal
    priorities): the world's condim 3 applies to every robot geom, so the links grip too, at
    their own 1.0 where the world's 0.9 is lower (docs/robot.md, "Contacts"). Read off CPU
    MuJoCo's contacts with the robot pressed 3 cm into the floor."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(C.HOME_KEY).id)
    data.qpos[2] -= 0.03
    mujoco.mj_forward(model, data)
    feet = {model.geom(name).id for name in (*C.FOOT_GEOMS, C.TORSO_GEOM)}
    links = [not {int(c.geom1), int(c.geom2)} & feet
             for c in (data.contact[i] for i in range(data.ncon))]
    assert 4 <= sum(links) < len(links)
    for i, link in enumerate(links):
        c = data.contact[i]
        assert (c.dim, c.friction[0]) == (3, pytest.approx(1.0 if link else 0.9))


def test_the_robot_stands_on_its_feet_not_on_its_links(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(C.HOME_KEY).id)
    mujoco.mj_forward(model, data)
    feet = [model.geom(name).id for name in C.FOOT_GEOMS]
    others = [g for g in robot.robot_geom_ids(model) if model.geom_contype[g] and g not in feet]
    lowest_foot = min(robot.geom_extents(model, data, [g])[0][2] for g in feet)
    lowest_link = min(robot.geom_extents(model, data, [g])[0][2] for g in others)
    assert lowest_link > lowest_foot + 0.001  # at least 1 mm of clearance under every link


def test_options_tuned_for_mjx(model):
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert model.opt.iterations <= 8
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP


@pytest.fixture(scope="module")
def sweep():
    return robot.sweep_femur()


def test_sweep_covers_the_range(sweep):
    lo, hi = sweep.femur_range
    assert sweep.femur[0] == pytest.approx(lo, abs=0.01)
    assert sweep.femur[-1] == pytest.approx(hi, abs=0.03)


def test_loop_closure_over_sweep(sweep):
    assert sweep.loop_residual.max() < 1e-3


def test_foot_path_is_straight(sweep):
    path = sweep.foot[:, [0, 2]]
    assert np.linalg.norm(path[-1] - path[0]) > 0.06  # a real stroke
    assert straightness(path) < 0.05


def test_scripted_jump_reaches_80_cm(jump):
    assert jump["distance"] >= 0.80


def test_loop_closure_over_scripted_jump(jump):
    assert jump["max_loop_residual"] < 1e-3


def test_scripted_jump_power_is_plausible(model, jump):
    """The 80 cm jump needs no more than about 0.4 W per gram of robot (all motors together)."""
    grams = robot.total_mass(model) * 1000
    assert jump["peak_power"] / grams < 0.42


def test_the_scripted_push_slips_on_a_floor_of_half_its_load():
    """tools/robot_report.py's friction study, by the randomisation's own friction setting: the
    same full-power push travels under half as far at the training range's low end (0.5) as at
    nominal (0.9), its foot sliding, and further at the high end (1.4) (docs/robustness.md)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "robot_report.py"
    spec = importlib.util.spec_from_file_location("robot_report", path)
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    low, nominal, high = (report.jump_at_friction(mu)["distance"] for mu in (0.5, 0.9, 1.4))
    assert low < 0.5 * nominal and nominal >= 0.80 and high > nominal
