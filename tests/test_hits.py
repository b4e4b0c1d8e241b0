"""Hits: a link or the torso touching the obstacle (or a platform's side), read at every physics
substep, the same in the MJX env and the CPU twin."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from locust_mjx.env import features as F
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.tasks import FixedTask

BOX, TORSO, LEG, FOOT, FLOOR = 9, 1, 3, 4, 0


def hand_frame():
    return F.Frame(act_qadr=np.arange(9), act_dadr=np.arange(9), gear=np.ones(9),
                   q_home=np.zeros(9), home_z=0.065, femur_max=1.2, foot_geoms=np.array([FOOT]),
                   leg_geoms=np.array([2, LEG]), torso_geom=TORSO, floor_geom=FLOOR,
                   obstacle_geom=BOX, timestep=0.001)


@pytest.mark.parametrize("xp", [np, jnp])
def test_what_counts_as_a_hit_by_hand(xp):
    geom = xp.array([[TORSO, BOX], [BOX, LEG], [FOOT, BOX], [LEG, FLOOR], [TORSO, BOX]])
    dist = xp.array([-1e-3, -1e-3, -1e-3, -1e-3, 2e-3])  # the last one is near, not touching
    top, side = xp.array([1.0, 1.0, 1.0, 1.0, 1.0]), xp.array([0.0, 0.0, 0.0, 0.0, 0.0])
    frame = hand_frame()
    # an over obstacle: any face; the foot and the floor contact never count
    np.testing.assert_array_equal(F.hits(geom, dist, top, False, frame, xp), [1.0, 1.0])
    # a platform: its top is ground (no hit), its side is a hit
    np.testing.assert_array_equal(F.hits(geom, dist, top, True, frame, xp), [0.0, 0.0])
    np.testing.assert_array_equal(F.hits(geom, dist, side, True, frame, xp), [1.0, 1.0])
    only_leg = xp.array([0.0, -1e-3, -1e-3, -1e-3, 1.0])
    np.testing.assert_array_equal(F.hits(geom, only_leg, side, True, frame, xp), [0.0, 1.0])


def link_box(model, data):
    """A 4 mm box around the middle of the first forelimb's lower link: 9 mm from its foot and
    2.5 cm from the torso (the upper link's middle is within 1 mm of the torso box)."""
    g = [g for g in range(model.ngeom) if model.geom_contype[g] == 2][1]
    return data.geom_xpos[g].copy(), np.full(3, 0.004)


@pytest.fixture(scope="module")
def twin_and_start():
    twin = CpuLocustEnv(EnvConfig())
    key, task = jax.random.PRNGKey(0), FixedTask("over", 0.5).to_task()
    twin.reset(key, task)
    pos, half = link_box(twin.model, twin.data)
    return twin, key, task, pos, half


def put_box_cpu(twin, pos, half):
    twin.model.geom_size[twin.frame.obstacle_geom] = half
    twin.data.mocap_pos[twin.model.body("obstacle").mocapid[0]] = pos
    mujoco.mj_forward(twin.model, twin.data)


def test_a_link_in_the_obstacle_is_a_leg_hit_in_mjx_and_the_cpu_twin(twin_and_start):
    twin, key, task, pos, half = twin_and_start
    twin.reset(key, task)
    put_box_cpu(twin, pos, half)
    *_, cpu = twin.step(np.zeros(9))
    env = LocustEnv(EnvConfig())
    s = env.reset_with_task(key, task)
    obstacle = env._mocap[0]
    s = s.replace(data=s.data.replace(mocap_pos=s.data.mocap_pos.at[obstacle].set(pos)),
                  info={**s.info, "box_half": jnp.asarray(half, jnp.float32)})
    mjx_metrics = jax.jit(env.step)(s, jnp.zeros(9)).metrics
    for m in (cpu, mjx_metrics):
        assert float(m["leg_hit"]) == 1.0 and float(m["torso_hit"]) == 0.0
        assert float(m["obstacle_hit"]) == 1.0 and float(m["reward/hit"]) < 0


def test_a_graze_in_one_substep_counts_for_the_control_step(twin_and_start, monkeypatch):
    twin, key, task, *_ = twin_and_start
    twin.reset(key, task)
    calls = []

    def third_substep_only(top_ok):
        calls.append(top_ok)
        return np.array([0.0, 1.0 if len(calls) == 3 else 0.0], np.float32)

    monkeypatch.setattr(twin, "_hits", third_substep_only)
    *_, m = twin.step(np.zeros(9))
    assert len(calls) == twin.n_substeps and m["leg_hit"] == 1.0
