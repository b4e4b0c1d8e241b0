"""The traction reward term (``RewardWeights.traction``): the feet's net ground force decoded from
the constraint forces by hand, against MuJoCo's ``mj_contactForce`` during a real push, its
excess over a friction cone by hand, the term in MJX against the CPU twin, and the back ends
that refuse it."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from locust_mjx.env import features as F
from locust_mjx.env import scene
from locust_mjx.env.config import EnvConfig, RewardWeights
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.locust_env import LocustEnv, robot_weight
from locust_mjx.evaluate.traction import ground_forces

TRACTION = EnvConfig(weights=RewardWeights(traction=1.0))


def test_feet_ground_force_and_its_excess_by_hand():
    model = scene.load_model()
    frame = F.Frame.from_model(model)
    foot, floor, torso = int(frame.foot_geoms[0]), frame.floor_geom, frame.torso_geom
    # three contacts of dimension 3 and one of dimension 1; normals straight up or down
    geom = np.array([[floor, foot], [foot, floor], [floor, torso], [floor, foot]])
    dist = np.array([-1e-4, -1e-4, -1e-4, -1e-4])
    up = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], float)  # rows: normal, tangent 1, tangent 2
    down = np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]], float)
    frames = np.stack([up, down, up, up])
    efc = np.array([1.0, 0.5, 0.25, 0.25,  # contact 0: normal 2, t1 (1 - 0.5) 0.9 = 0.45, t2 0
                    0.5, 0.5, 1.0, 0.0,  # contact 1: normal 2, t1 0, t2 0.9
                    9.0, 9.0, 9.0, 9.0,  # the torso's: not a foot
                    7.0])  # the dimension-1 contact's single row
    address, friction = np.array([0, 4, 8, 12]), np.full((4, 5), 0.9)
    dims = np.array([3, 3, 3, 1])
    force = F.feet_ground_force(geom, dist, frames, efc, address, friction, dims, frame, np)
    # contact 0 acts on the foot (its second geom): world (0.45, 0, 2); contact 1 acts on the
    # floor, normal down: on the floor (0, -0.9, -2), on the foot (0, 0.9, 2)
    np.testing.assert_allclose(force, [0.45, 0.9, 4.0], atol=1e-12)
    w = 1.5
    horizontal = np.hypot(0.45, 0.9)
    assert F.push_excess(force, 0.5, w, np) == 0.0  # 1.01 N across, 4 N down: a ratio of 0.25
    assert F.push_excess(force, 0.1, w, np) == pytest.approx((horizontal - 0.4) / w)
    assert F.push_excess(np.array([0.0, 0.0, 1.0]), 0.5, w, np) == 0.0
    assert F.push_excess(np.array([1.0, 0.0, -1.0]), 0.5, w, np) == pytest.approx(1.0 / w)


def test_the_twins_force_is_mujocos_contact_force_during_a_push():
    """A 3-step full hind push from the reporting start: at every substep the net force from
    the decoded constraint forces equals evaluate.traction's, read with mj_contactForce."""
    twin = CpuLocustEnv(TRACTION)
    twin.reset(jax.random.PRNGKey(10000))
    seen = []

    def check(data):
        c = data.contact
        if data.ncon == 0:  # in the air
            seen.append((0.0, 0.0, *ground_forces(twin.model, data, twin.frame)[:2]))
            return
        ours = F.feet_ground_force(c.geom, c.dist, c.frame.reshape(-1, 3, 3), data.efc_force,
                                   c.efc_address, c.friction, c.dim, twin.frame, np)
        n, t, _ = ground_forces(twin.model, data, twin.frame)
        seen.append((ours[2], np.hypot(ours[0], ours[1]), n, t))

    twin.on_substep = check
    push = np.zeros(9, np.float32)
    push[8] = 1.0
    metrics = [twin.step(push)[-1] for _ in range(3)]
    seen = np.array(seen)
    assert len(seen) == 3 * twin.n_substeps and seen[:, 0].max() > 2 * robot_weight(twin.model)
    np.testing.assert_allclose(seen[:, 0], seen[:, 2], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(seen[:, 1], seen[:, 3], rtol=1e-9, atol=1e-9)
    # and the step's term is minus the mean excess of its substeps
    weight = robot_weight(twin.model)
    last = seen[-twin.n_substeps:]
    excess = np.maximum(last[:, 1] - 0.5 * np.maximum(last[:, 0], 0), 0) / weight
    assert metrics[-1]["reward/traction"] == pytest.approx(-excess.mean(), rel=1e-5, abs=1e-7)


@pytest.mark.timeout(600)
def test_mjx_and_the_twin_give_the_same_traction_term():
    env = LocustEnv(TRACTION)
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    state = jax.jit(jax.vmap(env.reset))(keys)
    step = jax.jit(jax.vmap(env.step))
    push = np.zeros((6, 9), np.float32)
    push[:3, 8] = 0.8
    mjx_terms = []
    for a in push:
        state = step(state, jnp.broadcast_to(jnp.asarray(a), (2, 9)))
        mjx_terms.append(np.asarray(state.metrics["reward/traction"]))
    mjx_terms = np.stack(mjx_terms, axis=1)
    for i, key in enumerate(keys):
        twin = CpuLocustEnv(TRACTION)
        twin.reset(key)
        twin_terms = [twin.step(a)[-1]["reward/traction"] for a in push]
        np.testing.assert_allclose(mjx_terms[i], twin_terms, rtol=0.1, atol=0.02)
    assert mjx_terms.min() < -0.05  # the push asks more of the ground than a floor of 0.5 gives


@pytest.mark.parametrize("impl", ["warp", "mujoco"])
def test_back_ends_without_substep_contact_forces_refuse_the_term(impl):
    with pytest.raises(ValueError, match="RewardWeights.traction reads the feet's contact forces"):
        EnvConfig(weights=RewardWeights(traction=1.0), impl=impl)
    assert mujoco  # the twin's forces are MuJoCo's own (above)
