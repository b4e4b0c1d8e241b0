"""The env with the outside world: gymnasium's checker, auto-reset, bad configs.

brax's PPO training on the env (through brax's own ``ppo.train`` with our training wrappers)
runs in tests/test_baselines.py, as the ``--algo ppo`` baseline."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from locust_mjx.env.config import EnvConfig, InitNoise, RewardWeights, walk_config
from locust_mjx.env.cpu_env import CpuLocustEnv, LocustGymEnv
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.tasks import FixedTask, TaskRanges
from locust_mjx.env.wrappers import wrap_for_training


def test_gymnasium_env_checker_passes_on_the_twin():
    env = LocustGymEnv(EnvConfig(episode_seconds=0.1))
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)


def test_auto_reset_starts_a_fresh_task():
    """A fresh task, step counter and hold (a one-step hold here) after the time limit."""
    env = wrap_for_training(LocustEnv(EnvConfig(episode_seconds=0.02, hold_steps=1)),
                            episode_length=2)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state = reset(jax.random.split(jax.random.PRNGKey(0), 4))
    first = np.asarray(state.info["task"].distance)
    holds = [np.asarray(state.info["hold_left"])]
    for _ in range(2):
        state = step(state, jnp.zeros((4, 9)))
        holds.append(np.asarray(state.info["hold_left"]))
    assert np.all(np.asarray(state.info["truncation"]) == 1.0)  # the time limit is a truncation
    state = step(state, jnp.zeros((4, 9)))
    holds.append(np.asarray(state.info["hold_left"]))
    after = np.asarray(state.info["task"].distance)
    assert np.all(after != first)  # every env drew a new task, none replayed its first one
    assert np.all(np.asarray(state.info["steps"]) == 1)
    # the hold runs out after one step, and the reset at the time limit brings it back
    assert [h.tolist() for h in holds] == [[1] * 4, [0] * 4, [1] * 4, [0] * 4]


def test_sideways_targets_leave_the_other_task_fields_as_drawn_before():
    from locust_mjx.env.tasks import sample_task

    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    ahead = jax.vmap(lambda k: sample_task(k, TaskRanges()))(keys)
    side = jax.vmap(lambda k: sample_task(k, TaskRanges(lateral=(-0.1, 0.1))))(keys)
    assert np.all(np.asarray(ahead.lateral) == 0.0)
    for name in ("kind", "distance", "height", "depth", "obstacle_x"):
        np.testing.assert_array_equal(getattr(ahead, name), getattr(side, name))
    lateral = np.asarray(side.lateral)
    assert np.all(np.abs(lateral) <= 0.1) and lateral.min() < -0.05 and lateral.max() > 0.05
    # kind, distance, height, depth, obstacle_x as the sampler before sideways targets (commit
    # 60d52bd) drew them from these keys
    before = [[2, 0.502548098564148, 0.0593138262629509, 0.052486006170511246, 0.26636046171188354],
              [2, 0.4684165418148041, 0.09190821647644043, 0.1459587663412094, 0.3129199147224426],
              [3, 0.6471043825149536, 0.1134953647851944, 0.16107697784900665, 0.3149110674858093],
              [3, 0.35362258553504944, 0.08739632368087769, 0.22362257540225983,
               0.3017619848251343]]
    drawn = jax.vmap(lambda k: sample_task(k, TaskRanges(lateral=(-0.1, 0.1))))(
        jax.random.split(jax.random.PRNGKey(3), 4))
    now = np.stack([np.asarray(getattr(drawn, f), np.float64)
                    for f in ("kind", "distance", "height", "depth", "obstacle_x")], axis=1)
    np.testing.assert_allclose(now, np.array(before), rtol=1e-6)  # batched: last-bit rounding


def test_a_sideways_target_is_where_the_twin_shows_and_measures_it():
    from locust_mjx.env import features as F
    from locust_mjx.evaluate import evaluation

    twin = CpuLocustEnv(EnvConfig(episode_seconds=0.02))
    obs = twin.reset(jax.random.PRNGKey(0), FixedTask("over", 0.5, lateral=-0.08).to_task())
    assert twin.info["target_pos"][:2] == pytest.approx([0.5, -0.08])
    from locust_mjx.env import scene

    _, marker = scene.mocap_ids(twin.model)
    assert twin.data.mocap_pos[marker][:2] == pytest.approx([0.5, -0.08])  # the scene's marker
    slot = [name for name, _, _ in F.OBS_SLOTS].index("target")
    start = sum(size for _, size, _ in F.OBS_SLOTS[:slot])
    torso = twin.data.qpos[:3]
    assert obs[start:start + 2] == pytest.approx([0.5 - torso[0], -0.08 - torso[1]], abs=1e-5)

    class Still:  # zero torques: the robot stays near the start, 0.5 m and 8 cm off the target
        net = type("Net", (), {"obs_size": obs.size})

        def __call__(self, obs):
            return np.zeros(9)

    ep = evaluation.run_episode(twin, Still(), FixedTask("over", 0.5, lateral=-0.08), 0)
    m = ep.metrics
    assert (m.target_x, m.target_y) == pytest.approx((0.5, -0.08))
    assert m.error_cm == pytest.approx(100 * np.hypot(m.landing_x - 0.5, m.landing_y + 0.08))
    assert m.error_cm > 40


def test_eval_grid_takes_sideways_offsets_and_names_a_bad_one():
    from locust_mjx.evaluate.evaluation import grid_tasks

    tasks = grid_tasks(["over"], [0.5], [0.06], [0.06], [0.2], [0.0, -0.1])
    assert [t.lateral for t in tasks] == [0.0, -0.1]
    with pytest.raises(ValueError, match="sideways target offset 0.3 m"):
        grid_tasks(["over"], [0.5], [0.06], [0.06], [0.2], [0.0, 0.3])


def test_walking_task_runs_on_flat_ground():
    twin = CpuLocustEnv(walk_config(noise=InitNoise(0, 0, 0, 0, 0, 0, 0)))
    twin.reset(jax.random.PRNGKey(0))
    assert int(twin.info["task"].kind) == 0 and twin.cfg.episode_steps() == 800
    _, reward, *_, metrics = twin.step(np.zeros(9))
    assert metrics["reward/flight"] == 0.0 and np.isfinite(reward)
    _, _, _, _, metrics = twin.step(np.r_[np.zeros(8), 1.0])  # a hind push is penalised energy
    assert metrics["reward/energy"] < 0


@pytest.mark.parametrize("make, message", [
    (lambda: EnvConfig(mode="swim"), "mode = 'swim'"),
    (lambda: EnvConfig(control_dt=-0.01), "control_dt = -0.01"),
    (lambda: LocustEnv(EnvConfig(control_dt=0.0105)), "control_dt = 0.0105"),
    (lambda: EnvConfig(flip_up_z=2.0), "flip_up_z = 2.0"),
    (lambda: EnvConfig(hold_steps=150), "hold_steps = 150 must lie in"),
    (lambda: EnvConfig(noise=InitNoise(joint=-1.0)), "InitNoise.joint = -1.0"),
    (lambda: EnvConfig(episode_seconds=float("nan")), "episode_seconds = nan"),
    (lambda: TaskRanges(types=("over", "sideways")), "sideways"),
    (lambda: TaskRanges(distance=(0.8, 0.4)), "distance = (0.8, 0.4)"),
    (lambda: TaskRanges(height=(0.0, 0.5)), "height = (0.0, 0.5)"),
    (lambda: TaskRanges(lateral=(0.0, 0.5)), "lateral = (0.0, 0.5)"),
    (lambda: FixedTask(lateral=-0.3), "lateral offset -0.3"),
    (lambda: FixedTask(kind="hop"), "unknown task type 'hop'"),
    (lambda: FixedTask(kind="over", distance=0.3, obstacle_x=0.3), "not before the target"),
    (lambda: FixedTask(kind="over", obstacle_x=0.05), "overlaps the robot"),
    (lambda: FixedTask(kind="up", distance=0.5, obstacle_x=0.6), "platform edge at 0.6"),
    (lambda: FixedTask(distance=3.0), "distance 3.0"),
    (lambda: EnvConfig(weights=RewardWeights(track=float("inf"))), "RewardWeights.track = inf"),
])
def test_bad_values_raise_errors_that_name_them(make, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make()


def test_to_heading_turns_a_world_vector_by_minus_the_yaw_by_hand():
    from locust_mjx.env import features as F

    yaw, roll = 0.3, 0.2  # the roll must not matter: the heading frame turns about z only
    # turned by the yaw about z, then rolled about the body's x: q_z(yaw) * q_x(roll)
    quat = np.array([np.cos(roll / 2) * np.cos(yaw / 2), np.sin(roll / 2) * np.cos(yaw / 2),
                     np.sin(roll / 2) * np.sin(yaw / 2), np.cos(roll / 2) * np.sin(yaw / 2)])
    for xp in (np, jnp):
        ahead = F.to_heading(xp.asarray([np.cos(yaw), np.sin(yaw), 0.1]), xp.asarray(quat), xp)
        np.testing.assert_allclose(np.asarray(ahead), [1.0, 0.0, 0.1], atol=1e-6)
        world_x = F.to_heading(xp.asarray([1.0, 0.0, 0.0]), xp.asarray(quat), xp)
        np.testing.assert_allclose(np.asarray(world_x), [np.cos(yaw), -np.sin(yaw), 0.0], atol=1e-6)


def test_target_frame_heading_shows_the_target_and_obstacle_turned_by_the_torsos_yaw():
    """The same noisy start in both frames: only the target and obstacle slots differ, by the
    torso's heading from MuJoCo's own rotation matrix; MJX's reset shows the same."""
    import mujoco

    from locust_mjx.env import features as F

    noise = InitNoise(yaw=0.3)  # a clearly turned start
    key, task = jax.random.PRNGKey(5), FixedTask("over", 0.6, lateral=0.03).to_task()
    world = CpuLocustEnv(EnvConfig(noise=noise)).reset(key, task)
    twin = CpuLocustEnv(EnvConfig(noise=noise, target_frame="heading"))
    heading = twin.reset(key, task)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, twin.data.qpos[3:7])
    facing = np.arctan2(mat[3], mat[0])  # the body x axis's angle on the ground plane
    assert abs(facing) > 0.05
    c, s = np.cos(facing), np.sin(facing)
    turn = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    moved = np.zeros(world.size, bool)
    for name in ("target", "obstacle_pos"):
        i = F.slot_start(name)
        np.testing.assert_allclose(heading[i:i + 3], turn @ world[i:i + 3], atol=1e-5)
        moved[i:i + 3] = True
    np.testing.assert_array_equal(heading[~moved], world[~moved])
    mjx_env = LocustEnv(EnvConfig(noise=noise, target_frame="heading"))
    mjx_obs = jax.jit(mjx_env.reset_with_task)(key, task).obs
    np.testing.assert_allclose(np.asarray(mjx_obs), heading, atol=1e-4)
