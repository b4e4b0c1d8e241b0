"""Batches under either MJX back end (locust_mjx.env.batch, LocustEnv.batch_*).

The Warp tests need warp-lang (on a CPU with its CPU kernel compiler, warp-clang): they are
skipped where it does not import, as on CI; docs/performance.md says how they were run.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env import batch as B
from locust_mjx.env import features as F
from locust_mjx.env import scene
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.tasks import FixedTask


@pytest.fixture(scope="module")
def frame():
    return F.Frame.from_model(scene.load_model())


def test_flat_contact_buffer_gives_each_env_its_own_touches(frame):
    """Warp's layout (one buffer, tagged by world, the tail unused) against each env's own
    contacts read one env at a time, as the JAX layout and the CPU twin read them."""
    rng = np.random.default_rng(0)
    n, n_contacts, n_used = 4, 40, 31
    geoms = np.concatenate([frame.foot_geoms, [frame.torso_geom, frame.floor_geom,
                                               frame.obstacle_geom, 0]])
    geom = rng.choice(geoms, size=(n_contacts, 2)).astype(np.int32)
    dist = rng.uniform(-0.01, 0.01, n_contacts).astype(np.float32)
    world = rng.integers(0, n - 1, n_contacts).astype(np.int32)  # env n-1 gets no contact
    got = np.asarray(B.flat_touching(jnp.asarray(geom), jnp.asarray(dist), jnp.asarray(world),
                                     n_used, n, frame))
    for env in range(n):
        mine = (world == env) & (np.arange(n_contacts) < n_used)
        want = F.touching(geom[mine], dist[mine], frame, np)
        np.testing.assert_array_equal(got[env], want, err_msg=f"env {env}")
    assert got[n - 1].sum() == 0
    # a contact past the used count is ignored even where it would touch
    assert np.asarray(B.flat_touching(jnp.asarray(geom), jnp.asarray(dist), jnp.asarray(world),
                                      0, n, frame)).sum() == 0


def test_warp_contact_buffer_holds_every_pair_that_may_collide():
    """Warp's broadphase puts its candidate pairs in the contact buffer and drops what does
    not fit: a world's share must hold every geom pair that contype and conaffinity let
    collide (none of the scene's are excluded or given explicitly)."""
    m = scene.load_model()
    assert m.npair == 0 and m.nexclude == 0
    pairs = sum(bool((m.geom_contype[i] & m.geom_conaffinity[j])
                     or (m.geom_contype[j] & m.geom_conaffinity[i]))
                for i in range(m.ngeom) for j in range(i + 1, m.ngeom)
                if m.geom_bodyid[i] != m.geom_bodyid[j])
    assert 50 < pairs <= B.WARP_CONTACTS_PER_WORLD


def test_select_takes_new_envs_where_asked():
    env = LocustEnv()
    reset = jax.jit(env.batch_reset)
    old = reset(jax.random.split(jax.random.PRNGKey(1), 3)).data
    new = reset(jax.random.split(jax.random.PRNGKey(2), 3)).data
    out = B.select(jnp.array([True, False, True]), new, old)
    for i, src in enumerate((new, old, new)):
        np.testing.assert_array_equal(out.qpos[i], src.qpos[i])
        np.testing.assert_array_equal(out.mocap_pos[i], src.mocap_pos[i])


def test_unknown_impl_is_named():
    with pytest.raises(ValueError, match="impl = 'cuda'"):
        EnvConfig(impl="cuda")
    with pytest.raises(ValueError, match="unknown MJX back end impl='cuda'"):
        B.require_impl("cuda")


def test_one_env_calls_refuse_warp_with_the_way_out(monkeypatch):
    env = LocustEnv()
    monkeypatch.setattr(env, "cfg", EnvConfig(impl="warp"))
    with pytest.raises(ValueError, match="use batch_reset and batch_step"):
        env.reset(jax.random.PRNGKey(0))


TASKS = [FixedTask(kind=k, distance=0.5) for k in ("over", "down", "up")]


def batch_tasks():
    return jax.tree.map(lambda *x: jnp.stack(x), *[t.to_task() for t in TASKS])


def open_loop(env: LocustEnv, steps: int):
    """qpos, observations and stages of a batch (one env per task) driven by the same
    open-loop actions, after a hold of 20 steps."""
    keys = jax.random.split(jax.random.PRNGKey(0), len(TASKS))
    state = jax.jit(env.batch_reset)(keys, batch_tasks())
    step = jax.jit(env.batch_step)
    t = jnp.arange(steps)[:, None] * 0.1 + jnp.arange(9)[None, :]
    qpos, obs, stages = [], [], []
    for action in 0.5 * jnp.sin(t):
        state = step(state, jnp.broadcast_to(action, (len(TASKS), 9)))
        qpos.append(np.asarray(state.data.qpos))
        obs.append(np.asarray(state.obs))
        stages.append(np.asarray(state.metrics["stage"]))
    return np.array(qpos), np.array(obs), np.array(stages)


def test_jax_batch_is_the_vmapped_env():
    env = LocustEnv(EnvConfig(hold_steps=2))
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    a = jax.jit(env.batch_reset)(keys)
    b = jax.jit(jax.vmap(env.reset))(keys)
    np.testing.assert_array_equal(a.obs, b.obs)
    action = jnp.full((2, 9), 0.3)
    np.testing.assert_array_equal(jax.jit(env.batch_step)(a, action).obs,
                                  jax.jit(jax.vmap(env.step))(b, action).obs)


@pytest.fixture(scope="module")
def warp():
    return pytest.importorskip("warp")


def test_warp_env_steps_as_the_jax_env(warp, capfd):
    """Under the hold the robot rests on its feet: both back ends agree closely; afterwards the
    open-loop push takes both off the ground and they part slowly (different solvers). Warp
    prints nothing about the solver caps the scene chose (it would, every step, by default)."""
    cfg = EnvConfig(hold_steps=20)
    jq, jo, js = open_loop(LocustEnv(cfg), 30)
    capfd.readouterr()
    wq, wo, ws = open_loop(LocustEnv(EnvConfig(hold_steps=20, impl="warp")), 30)
    assert "iterations limit" not in capfd.readouterr().out
    assert np.abs(jq[:20] - wq[:20]).max() < 1e-4
    assert np.abs(jq - wq).max() < 5e-3
    np.testing.assert_array_equal(js, ws)  # the same stages, from each env's own contacts
    assert np.all(np.isfinite(wo))


def test_warp_env_steps_each_envs_own_physics_as_the_jax_env(warp):
    """The training presets' randomised physics under Warp, with one step of latency: each env's
    draw becomes per-world model fields. The same keys give both back ends the same draws, and
    the same open-loop actions the same motion to 0.005 in every qpos entry (m or rad) and 1 mm
    in the torso's position (the env with 17% less armature parts most, during the hold), which
    is not the nominal model's."""
    import dataclasses  # noqa: PLC0415

    from locust_mjx.run.config import PRESETS  # noqa: PLC0415

    physics = dataclasses.replace(PRESETS["fast"][1].env.physics, latency_steps=(1, 1))
    jq, _, js = open_loop(LocustEnv(EnvConfig(hold_steps=20, physics=physics)), 30)
    wq, wo, ws = open_loop(LocustEnv(EnvConfig(hold_steps=20, physics=physics, impl="warp")), 30)
    nq, _, _ = open_loop(LocustEnv(EnvConfig(hold_steps=20, impl="warp")), 30)
    keys = jax.random.split(jax.random.PRNGKey(0), len(TASKS))
    draws = [jax.jit(LocustEnv(EnvConfig(physics=physics, impl=impl)).batch_reset)(
        keys, batch_tasks()).info["physics"] for impl in ("jax", "warp")]
    for name in draws[0]:
        np.testing.assert_array_equal(draws[0][name], draws[1][name])
        want = len(TASKS) if name != "latency" else 1  # every env one step late
        assert len(np.unique(np.asarray(draws[0][name]))) == want, name
    assert np.abs(jq - wq).max() < 5e-3
    assert np.abs(jq[..., :3] - wq[..., :3]).max() < 1e-3
    np.testing.assert_array_equal(js, ws)
    assert np.all(np.isfinite(wo))
    assert np.abs(nq - wq).max() > 10 * np.abs(jq - wq).max()


def test_warp_keeps_its_overflow_warnings_but_the_solver_caps(warp):
    from mujoco.mjx.third_party.mujoco_warp import OverflowType  # noqa: PLC0415

    flags = OverflowType(LocustEnv(EnvConfig(impl="warp")).mjx_model.opt._impl.warn_overflow)  # noqa: SLF001
    assert OverflowType.NARROWPHASE in flags and OverflowType.NJMAX_NNZ in flags
    assert OverflowType.ITERATIONS not in flags and OverflowType.LS_ITERATIONS not in flags


def test_training_on_warp_refuses_what_splits_the_batch_itself():
    from locust_mjx.run.config import TrainConfig  # noqa: PLC0415

    for change in ({"algo": "ppo"}, {"devices": 2}, {"distributed": True}):
        with pytest.raises(ValueError, match="use env.impl='jax' for those"):
            TrainConfig(env=EnvConfig(impl="warp"), **change)
    TrainConfig(env=EnvConfig(impl="warp"))  # sac on one device: fine
