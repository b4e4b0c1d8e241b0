"""Domain randomisation (locust_mjx.env.physics): per-episode draws on device, the same physics in
the MJX env and the CPU twin, and the latency."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx import constants as C
from locust_mjx.env import physics
from locust_mjx.env.config import TRAIN_PHYSICS, EnvConfig, PhysicsRanges
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.tasks import FixedTask

fixed = PhysicsRanges.fixed


# every factor at an end of the training range
EXTREME = fixed(mass_scale=1.15, friction=0.5, motor_scale=0.9, damping_scale=1.2,
                armature_scale=0.8, latency_steps=1)


def test_a_batch_of_8_envs_gets_8_different_physics():
    env = LocustEnv(EnvConfig(physics=TRAIN_PHYSICS))
    state = jax.jit(env.batch_reset)(jax.random.split(jax.random.PRNGKey(3), 8))
    p = {k: np.asarray(v) for k, v in state.info["physics"].items()}
    for name, (lo, hi) in (("mass", (0.85, 1.15)), ("friction", (0.5, 1.4)), ("motor", (0.9, 1.1)),
                           ("damping", (0.8, 1.2)), ("armature", (0.8, 1.2))):
        assert len(set(p[name].tolist())) == 8, name
        assert np.all((p[name] >= lo) & (p[name] <= hi)), name
    assert set(p["latency"].tolist()) == {0, 1}
    # and the models the envs step with differ in those fields, per env
    models = jax.vmap(env._model_for)(state.info)
    torso = env.mj_model.body(C.TORSO).id
    np.testing.assert_allclose(np.asarray(models.body_mass)[:, torso],
                               env.mj_model.body_mass[torso] * p["mass"], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(models.actuator_gear)[:, 0, 0],
                               env.mj_model.actuator_gear[0, 0] * p["motor"], rtol=1e-6)


def test_apply_cpu_writes_the_factors_by_hand():
    twin = CpuLocustEnv(EnvConfig())
    m, nominal = twin.model, physics.Nominal.of(twin.model)
    physics.apply_cpu(m, nominal, {"mass": 1.1, "friction": 0.6, "motor": 0.9, "damping": 1.2,
                                   "armature": 0.8, "latency": 1})
    torso, floor, obstacle = (m.body(C.TORSO).id, m.geom(C.FLOOR_GEOM).id,
                              m.geom(C.OBSTACLE_GEOM).id)
    assert m.body_mass[torso] == pytest.approx(1.1 * nominal.body_mass[torso])
    assert m.body_mass[0] == nominal.body_mass[0]  # the world and the mocap bodies keep theirs
    np.testing.assert_allclose(m.body_inertia[torso], 1.1 * nominal.body_inertia[torso])
    for g in (floor, obstacle, m.geom(C.FOOT_GEOMS[0]).id):
        assert m.geom_friction[g, 0] == pytest.approx(0.6)
        assert m.geom_friction[g, 1] == nominal.geom_friction[g, 1]  # torsional kept
    np.testing.assert_allclose(m.actuator_gear[:, 0], 0.9 * nominal.actuator_gear[:, 0])
    motors = np.zeros(m.nv, bool)
    motors[[m.jnt_dofadr[m.joint(j).id] for j in C.ACTUATED_JOINTS]] = True
    np.testing.assert_allclose(m.dof_damping[motors], 1.2 * nominal.dof_damping[motors])
    np.testing.assert_allclose(m.dof_armature[motors], 0.8 * nominal.dof_armature[motors])
    # the passive joints' regularisers stay as compiled
    np.testing.assert_array_equal(m.dof_damping[~motors], nominal.dof_damping[~motors])
    np.testing.assert_array_equal(m.dof_armature[~motors], nominal.dof_armature[~motors])


def test_a_latency_of_one_step_gives_the_motors_the_action_before():
    twin = CpuLocustEnv(EnvConfig(physics=fixed(latency_steps=1)))
    twin.reset(jax.random.PRNGKey(0), FixedTask("over", 0.5).to_task())
    first, second = np.full(9, 0.3), np.full(9, -0.2)
    twin.step(first)
    np.testing.assert_array_equal(twin.applied, np.zeros(9))  # nothing has arrived yet
    twin.step(second)
    np.testing.assert_allclose(twin.applied, first)
    nominal = CpuLocustEnv(EnvConfig())
    nominal.reset(jax.random.PRNGKey(0), FixedTask("over", 0.5).to_task())
    nominal.step(first)
    np.testing.assert_allclose(nominal.applied, first)


def actions(n=15):
    """A push of the femur and a forelimb swing, then a tuck: a take-off's worth of contact."""
    return [np.concatenate([np.full(8, 0.5 if t < 8 else -0.3), [0.8 if t < 8 else -0.5]])
            for t in range(n)]


KEY, TASK = jax.random.PRNGKey(1), FixedTask("over", 0.5)


def cpu_path(physics_ranges):
    twin = CpuLocustEnv(EnvConfig(physics=physics_ranges))
    twin.reset(KEY, TASK.to_task())
    path = []
    for a in actions():
        twin.step(a)
        path.append(twin.data.qpos[:3].copy())
    return np.array(path)


def mjx_path(physics_ranges):
    env = LocustEnv(EnvConfig(physics=physics_ranges))
    s = jax.jit(env.reset_with_task)(KEY, TASK.to_task())
    step, path = jax.jit(env.step), []
    for a in actions():
        s = step(s, jnp.asarray(a, jnp.float32))
        path.append(np.asarray(s.data.qpos[:3]))
    return np.array(path)


def test_mjx_and_the_cpu_twin_step_the_same_draw_alike():
    """Every factor at an end of its range (latency 1): MJX and the twin agree on the torso's
    path over 0.15 s of push-off within 2 mm (float32 against float64, the same model and
    solver; tests/test_env.py argues the size), and that path is not the nominal one (the draw
    moves it by more than the tolerance)."""
    cpu = cpu_path(EXTREME)
    assert np.max(np.abs(cpu - mjx_path(EXTREME))) < 2e-3
    assert np.max(np.abs(cpu_path(PhysicsRanges()) - cpu)) > 5e-3
