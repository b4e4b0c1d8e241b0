"""The CPU MuJoCo batch (env.impl 'mujoco') against the CPU twin and the MJX env's wrappers.

The batch steps every env as the twin does, bit for bit: physics state, observation, reward,
termination and every metric (the episode logic is the same NumPy code on a leading env axis,
the physics the same MuJoCo calls). Its time limit and fresh-task auto-reset are the MJX
training wrappers': the same steps, truncations, keys and tasks.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from locust_mjx.env import episode, scene
from locust_mjx.env import features as F
from locust_mjx.env.config import TRAIN_PHYSICS, EnvConfig
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.host_env import HostBatchEnv
from locust_mjx.env.host_physics import STATE_SPEC, Readout
from locust_mjx.env.tasks import FixedTask


def twin_state(twin: CpuLocustEnv) -> np.ndarray:
    state = np.empty(mujoco.mj_stateSize(twin.model, STATE_SPEC))
    mujoco.mj_getState(twin.model, twin.data, state, STATE_SPEC)
    return state


def test_the_sensor_readout_finds_the_hits_and_touches_of_mjdata_contacts():
    """Over random poses of the robot in and on the obstacle, the contact sensors' slots give
    the hit and touch flags that MjData's own contact list gives (features.hits / touching)."""
    readout = Readout.build()
    m, frame = readout.model, F.Frame.from_model(readout.model)
    d = mujoco.MjData(m)
    m.geom_size[frame.obstacle_geom] = [0.2, 0.3, 0.05]
    obstacle = m.body("obstacle").mocapid[0]
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(600):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[0:3] = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.15])
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        d.qpos[7:] += rng.uniform(-0.5, 0.5, m.nq - 7)
        d.mocap_pos[obstacle] = [0.0, 0.0, 0.05]
        mujoco.mj_forward(m, d)
        c = d.contact
        dist, normal_z = readout.hits.read(d.sensordata)
        for top_ok in (False, True):
            want = F.hits(c.geom, c.dist, c.frame[:, 2], top_ok, frame, np)
            np.testing.assert_array_equal(
                F.hits(readout.hits.geom, dist, normal_z, top_ok, frame, np), want)
            hits += want.sum()
        touch_dist, _ = readout.touch.read(d.sensordata)
        np.testing.assert_array_equal(F.touching(readout.touch.geom, touch_dist, frame, np),
                                      F.touching(c.geom, c.dist, frame, np))
    assert hits > 100  # the poses do hit, as torso and as links, on the top and on the sides


TASKS = (FixedTask("over", 0.5, 0.12, 0.1, 0.16), FixedTask("up", 0.5, 0.08, 0.06, 0.12),
         FixedTask("down", 0.5, 0.1), FixedTask("flat", 0.5))


def test_the_batch_steps_each_env_as_the_twin_bit_for_bit():
    """Randomised physics, a latency, the start hold, the heading frame, 0.3 s episodes: every
    array the batch gives equals the twin's, to the last bit, for 80 steps of random actions,
    through terminations and time limits, the twin of a finished env reset from the key the
    MJX wrappers reset it with."""
    cfg = EnvConfig(physics=TRAIN_PHYSICS, hold_steps=3, target_frame="heading",
                    episode_seconds=0.3)
    n = len(TASKS)
    keys = jax.random.split(jax.random.PRNGKey(11), n)
    tasks = jax.tree.map(lambda *x: jnp.stack(x), *[t.to_task() for t in TASKS])
    env = HostBatchEnv(cfg, n, threads=2)
    state = env.reset(keys, tasks)
    twins = [CpuLocustEnv(cfg) for _ in range(n)]
    obs = np.stack([tw.reset(k, t.to_task()) for tw, k, t in zip(twins, keys, TASKS, strict=True)])
    np.testing.assert_array_equal(state.obs, obs)
    box = scene.obstacle_geom_id(env.readout.model)
    for i, model in enumerate(env.physics.models):  # each env's own obstacle and physics draw
        np.testing.assert_array_equal(model.geom_size[box], twins[i].model.geom_size[box])
        for name in env.physics.nominal.fields({k: 1.0 for k in state.info["physics"]}):
            np.testing.assert_array_equal(getattr(model, name), getattr(twins[i].model, name))
    assert episode.platform_top_allowed(state.info["task"].kind).shape == (n,)
    rng = np.random.default_rng(0)
    hit, some_ended = 0.0, 0
    for _ in range(80):
        action = rng.uniform(-1, 1, (n, 9)).astype(np.float32)
        before = state.info["rng"]
        state = env.step(state, action)
        for i, twin in enumerate(twins):
            obs, reward, terminated, truncated, metrics = twin.step(action[i])
            np.testing.assert_array_equal(state.last_obs[i], obs)
            assert state.reward[i] == reward and state.done[i] == (terminated or truncated)
            assert state.truncation[i] == truncated
            assert {k: state.metrics[k][i] for k in metrics} == metrics
            if state.done[i]:  # the fresh episode, as the twin starts it from the same key
                obs = twin.reset(jax.random.split(before[i])[1])
                np.testing.assert_array_equal(state.info["rng"][i], twin.info["rng"])
            np.testing.assert_array_equal(state.physics[i], twin_state(twin))
            np.testing.assert_array_equal(state.obs[i], obs)
        hit += state.metrics["obstacle_hit"].sum()
        some_ended += 0 < state.done.sum() < n
    env.close()
    assert hit > 0  # the obstacle was hit, so the per-substep hit sensors were read
    assert some_ended  # some steps restarted some of the envs and not others


def test_a_diverged_step_ends_the_episode_where_it_began():
    """MuJoCo resets an env whose velocity is absurd: the batch reports it as the MJX env does
    (done, nonfinite, zero reward) and keeps the state it started the step from."""
    env = HostBatchEnv(EnvConfig(), 2, threads=1)
    state = env.reset(jax.random.split(jax.random.PRNGKey(0), 2))
    physics = state.physics.copy()
    env.physics.qvel(physics)[1, 0] = 1e12  # MuJoCo's bad-velocity warning: it resets the data
    state = env.advance(state.replace(physics=physics), np.zeros((2, 9)))
    np.testing.assert_array_equal(state.done, [0.0, 1.0])
    np.testing.assert_array_equal(state.metrics["nonfinite"], [0.0, 1.0])
    assert state.reward[1] == 0.0 and state.metrics["reward/track"][1] == 0.0
    np.testing.assert_array_equal(state.physics[1], physics[1])
    env.close()


@pytest.mark.timeout(600)
def test_time_limit_and_auto_reset_are_the_mjx_wrappers():
    """The MJX env's own test setting (tests/test_env_integration.py: a one-step hold, a
    two-step time limit): steps, truncations, keys, tasks, holds and the first observations
    of the fresh episodes are the MJX wrappers', the returns those of its physics."""
    from locust_mjx.env.locust_env import LocustEnv
    from locust_mjx.env.wrappers import wrap_for_training

    cfg = EnvConfig(episode_seconds=0.02, hold_steps=1)
    mjx_env = wrap_for_training(LocustEnv(cfg), episode_length=2)
    reset, step = jax.jit(mjx_env.reset), jax.jit(mjx_env.step)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    env = HostBatchEnv(cfg, 4, threads=1)
    ours, theirs = env.reset(keys), reset(keys)
    for t in range(5):
        ours, theirs = env.step(ours, np.zeros((4, 9))), step(theirs, jnp.zeros((4, 9)))
        info = theirs.info
        for name, mine, want in (("done", ours.done, theirs.done),
                                 ("truncation", ours.truncation, info["truncation"]),
                                 ("steps", ours.steps, info["steps"]), ("rng", ours.info["rng"], info["rng"]),
                                 ("hold_left", ours.info["hold_left"], info["hold_left"]),
                                 *[(f"task.{k}", getattr(ours.info["task"], k), getattr(info["task"], k))
                                   for k in ("kind", "distance", "height", "depth", "obstacle_x")]):
            np.testing.assert_array_equal(mine, np.asarray(want), err_msg=f"step {t}: {name}")
        if t % 2 == 1:  # a time limit: every env has a fresh start, from the same key and task
            np.testing.assert_allclose(ours.obs, theirs.obs, atol=1e-5)
        np.testing.assert_allclose(ours.episode_return, info["episode_metrics"]["sum_reward"],
                                   atol=1e-2)
    env.close()


def test_a_terminated_env_restarts_as_the_twin_resets_from_the_wrappers_key():
    """Every step ends every episode (the bounds leave no room): each env restarts from the
    second half of its key's split, as the MJX wrappers reset it, and the twin reset with that
    key starts the same episode."""
    cfg = EnvConfig(bounds=(1.0, 1.6, 0.6))
    env, twin = HostBatchEnv(cfg, 3, threads=1), CpuLocustEnv(cfg)
    state = env.reset(jax.random.split(jax.random.PRNGKey(4), 3))
    for _ in range(3):
        before = state.info["rng"]
        state = env.step(state, np.zeros((3, 9)))
        np.testing.assert_array_equal(state.done, 1.0)
        np.testing.assert_array_equal(state.truncation, 0.0)
        for i in range(3):
            obs = twin.reset(jax.random.split(before[i])[1])
            np.testing.assert_array_equal(state.obs[i], obs)
            np.testing.assert_array_equal(state.info["rng"][i], twin.info["rng"])
            np.testing.assert_array_equal(env.physics.qpos(state.physics)[i], twin.data.qpos)
    assert np.all(state.steps == 1)
    env.close()


def test_bad_sizes_are_one_line_errors():
    with pytest.raises(ValueError, match="num_envs = 0"):
        HostBatchEnv(EnvConfig(), 0)
    with pytest.raises(ValueError, match="threads = 0"):
        HostBatchEnv(EnvConfig(), 2, threads=0)
    env = HostBatchEnv(EnvConfig(), 2, threads=1)
    with pytest.raises(ValueError, match="3 keys for 2 envs"):
        env.reset(jax.random.split(jax.random.PRNGKey(0), 3))
    env.close()
