"""The scene in MJX: loads, steps under vmap with one task per env, and agrees with CPU MuJoCo."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from locust_mjx.env import scene

N_STEPS = 200
# (type, distance, height, depth, obstacle_x): 8 different tasks in one batch
TASKS = np.array([
    (scene.FLAT, 0.40, 0.00, 0.06, 0.20),
    (scene.OVER, 0.50, 0.05, 0.06, 0.20),
    (scene.OVER, 0.60, 0.12, 0.40, 0.35),
    (scene.DOWN, 0.45, 0.04, 0.06, 0.20),
    (scene.DOWN, 0.70, 0.12, 0.06, 0.20),
    (scene.UP, 0.55, 0.03, 0.06, 0.30),
    (scene.UP, 0.70, 0.10, 0.06, 0.45),
    (scene.OVER, 0.40, 0.02, 0.04, 0.15),
])


def controls(n_steps):
    """A smooth open-loop sequence: forelimbs sway, the femur pushes gently then relaxes."""
    t = np.arange(n_steps)[:, None] * 0.001
    phase = np.arange(9)[None, :]
    u = 0.2 * np.sin(2 * np.pi * 3 * t + phase)
    u[:, 8] = 0.1 * np.sin(np.pi * t[:, 0] / 0.2)
    return u


@pytest.fixture(scope="module")
def model():
    return scene.load_model()


@pytest.fixture(scope="module")
def rollout(model):
    mx = mjx.put_model(model)
    gid = scene.obstacle_geom_id(model)
    mocap = scene.mocap_ids(model)

    def one_env(task, ctrl_seq):
        lay = scene.layout(task[0].astype(int), *task[1:], xp=jnp)
        m = scene.with_box_size(mx, gid, lay.box_half)
        d = mjx.make_data(m)
        d = d.replace(qpos=jnp.asarray(scene.home_qpos(model)).at[2].add(lay.start_z),
                      mocap_pos=scene.place_mocap(d.mocap_pos, mocap, lay))

        def body(d, u):
            d = mjx.step(m, d.replace(ctrl=u))
            return d, d.qpos

        _, qpos = jax.lax.scan(body, d, ctrl_seq)
        return qpos

    return jax.jit(jax.vmap(one_env, in_axes=(0, None)))


@pytest.fixture(scope="module")
def mjx_qpos(rollout):
    return np.asarray(rollout(jnp.asarray(TASKS, jnp.float32), jnp.asarray(controls(N_STEPS),
                                                                           jnp.float32)))


def cpu_qpos(model_proto, task):
    model = mujoco.MjModel.from_xml_path(str(scene.C.SCENE_XML))
    data = mujoco.MjData(model)
    lay = scene.layout(int(task[0]), *task[1:])
    scene.apply_layout_cpu(model, data, lay, scene.max_box_half(model))
    data.qpos[:] = scene.home_qpos(model, float(lay.start_z))
    out = []
    for u in controls(N_STEPS):
        data.ctrl[:] = u
        mujoco.mj_step(model, data)
        out.append(data.qpos.copy())
    return np.array(out)


def test_put_model_and_batch_is_finite(mjx_qpos):
    assert mjx_qpos.shape == (len(TASKS), N_STEPS, 26)
    assert np.all(np.isfinite(mjx_qpos))


def test_each_env_sees_its_own_obstacle(mjx_qpos):
    """Robots started on platforms of different heights stay on them, and the same controls
    lift each by the same amount above its own surface: per-env geometry works in one batch."""
    start_z = np.where(TASKS[:, 0] == scene.DOWN, TASKS[:, 2], 0.0)
    rise = mjx_qpos[:, -1, 2] - start_z
    assert np.ptp(rise) < 0.005, rise
    assert rise.min() > 0.04  # standing on its feet, not fallen through


def test_mjx_agrees_with_cpu(model, mjx_qpos):
    """Torso position within 2 mm over 200 steps (0.2 s) of the same controls.

    MJX steps in float32 and CPU MuJoCo in float64 with the same solver settings; on this model
    the two stay within 1 mm over 0.2 s of gentle motion (contacts held), so 2 mm leaves margin
    while still catching a wrong option, a missing constraint or a misplaced obstacle (each of
    which moves the torso by centimetres).
    """
    for i, task in enumerate(TASKS):
        ref = cpu_qpos(model, task)
        err = np.linalg.norm(mjx_qpos[i, :, :3] - ref[:, :3], axis=-1)
        assert err.max() < 2e-3, f"task {i}: {err.max():.4f} m"


@pytest.mark.timeout(600)
def test_many_envs_step_twice_without_hanging(model):
    """Guard for the XLA:CPU scheduler hang (HAZARDS): a few hundred envs, stepped twice."""
    mx = mjx.put_model(model)
    d0 = mjx.make_data(mx).replace(qpos=jnp.asarray(scene.home_qpos(model)))
    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (256, *x.shape)), d0)
    step = jax.jit(jax.vmap(mjx.step, in_axes=(None, 0)))
    batch = step(mx, batch)
    batch = step(mx, batch)
    assert np.all(np.isfinite(np.asarray(batch.qpos)))
