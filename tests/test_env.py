"""The MJX env and its CPU twin: shapes, tasks, stages, agreement, non-finite states."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env import features as F
from locust_mjx.env import scene
from locust_mjx.env.config import EnvConfig, InitNoise
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.robot import scripted

N_ENVS = 8
N_STEPS = 12


@pytest.fixture(scope="module")
def env():
    return LocustEnv(EnvConfig())


@pytest.fixture(scope="module")
def batched(env):
    return jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def distinct_keys(env, n=N_ENVS):
    """n reset keys whose sampled tasks cover all four types (two of each)."""
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    kinds = np.asarray(jax.vmap(lambda k: env.reset(k).info["task"].kind)(keys))
    chosen = np.concatenate([np.flatnonzero(kinds == t)[:2] for t in range(4)])
    assert len(chosen) == n
    return keys[chosen]


def fixed_actions(n_steps=N_STEPS):
    t = np.arange(n_steps)[:, None]
    a = 0.3 * np.sin(0.5 * t + np.arange(9)[None])
    a[:3, 8], a[3:, 8] = 0.6, -0.3  # a hind push, then tuck
    return a.astype(np.float32)


@pytest.fixture(scope="module")
def mjx_rollout(env, batched):
    reset, step = batched
    keys = distinct_keys(env)
    state = reset(keys)
    out = {"obs": [state.obs], "reward": [], "done": [], "stage": [], "energy": []}
    for a in fixed_actions():
        state = step(state, jnp.broadcast_to(jnp.asarray(a), (N_ENVS, 9)))
        for k, v in (("obs", state.obs), ("reward", state.reward), ("done", state.done),
                     ("stage", state.metrics["stage"]), ("energy", state.metrics["energy"])):
            out[k].append(np.asarray(v))
    return keys, state, {k: np.stack(v, axis=1) for k, v in out.items()}


def test_shapes_and_finite_on_8_different_tasks(env, mjx_rollout):
    _, state, out = mjx_rollout
    kinds = np.asarray(state.info["task"].kind)
    assert sorted(kinds.tolist()) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert out["obs"].shape == (N_ENVS, N_STEPS + 1, env.observation_size)
    assert out["reward"].shape == (N_ENVS, N_STEPS)
    assert all(np.all(np.isfinite(v)) for v in out.values())
    assert np.all(out["energy"] > 0)  # the motors did work


# per observation slot: the largest difference allowed between MJX and the CPU twin (scaled units)
VELOCITY_SLOTS = {"lin_vel", "ang_vel", "joint_vel"}
SLOT_ATOL = {name: (0.15 if name in VELOCITY_SLOTS else 0.05 if name == "joint_pos" else 0.02)
             for name, _, _ in F.OBS_SLOTS}
SLOTS = np.concatenate([[name] * size for name, size, _ in F.OBS_SLOTS])  # per obs value
ATOL = np.array([SLOT_ATOL[name] for name in SLOTS])


def test_mjx_and_cpu_twin_agree(mjx_rollout):
    """MJX and the CPU twin over 12 control steps (0.12 s, a 60% hind push-off, then a tuck)
    of the same actions, on every task type.

    Tolerances: torso position and attitude, target and obstacle slots within 0.02; joint angles
    within 0.05 rad (the 3 g forelimb links swing freely); scaled velocity slots within 0.15
    (3 rad/s of joint speed; the femur reaches 40 rad/s); rewards within 0.03 + 5% (push-off
    penalties reach -1.4). MJX runs float32 and CPU MuJoCo float64 with the same model and
    solver; contacts of the light links are where they differ most. A wrong slot, sign, scale,
    stage or term is off by far more.
    """
    keys, _, out = mjx_rollout
    for i, key in enumerate(keys):
        twin = CpuLocustEnv(EnvConfig())
        obs = [twin.reset(key)]
        rewards = []
        for a in fixed_actions():
            o, r, *_ = twin.step(a)
            obs.append(o)
            rewards.append(r)
        err = np.abs(out["obs"][i] - np.stack(obs))
        worst = np.unravel_index(np.argmax(err / ATOL), err.shape)
        assert np.all(err <= ATOL), (f"env {i}: slot {SLOTS[worst[1]]} at step {worst[0]} is off "
                                     f"by {err[worst]:.4f}")
        np.testing.assert_allclose(out["reward"][i], rewards, rtol=0.05, atol=0.03, err_msg=f"env {i}")


def test_nonfinite_state_ends_episode_with_finite_outputs(env, batched, mjx_rollout):
    _, step = batched
    _, state, _ = mjx_rollout
    # a finite state whose next physics step overflows: the env must not pass on the inf/NaN
    bad_qvel = state.data.qvel.at[0, 6:14].set(1e30)
    state = state.replace(data=state.data.replace(qvel=bad_qvel))
    nxt = step(state, jnp.zeros((N_ENVS, 9)))
    assert float(nxt.done[0]) == 1.0 and float(nxt.metrics["nonfinite"][0]) == 1.0
    assert np.all(np.isfinite(np.asarray(nxt.obs))) and np.all(np.isfinite(np.asarray(nxt.reward)))
    assert float(nxt.reward[0]) == 0.0
    assert np.all(np.asarray(nxt.metrics["nonfinite"][1:]) == 0.0)


def test_stages_in_order_on_scripted_jump():
    """Take-off, soaring, landing, in that order, on the scripted jump in the CPU twin."""
    cfg = EnvConfig(fixed_task=FixedTask("flat", 0.8), noise=InitNoise(0, 0, 0, 0, 0, 0, 0))
    twin = CpuLocustEnv(cfg)
    twin.reset(jax.random.PRNGKey(0))
    stages = []
    max_torque = twin.frame.gear[8]
    for k in range(200):
        femur_speed = twin.data.qvel[twin.frame.act_dadr[8]]
        a = scripted.jump_action(k * cfg.control_dt, femur_speed, max_torque, 62.0)
        _, _, terminated, _, m = twin.step(a)
        stages.append(int(m["stage"]))
        if terminated:
            break
    changes = [s for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]]
    assert changes == [F.TAKEOFF, F.SOARING, F.LANDING]
    assert terminated  # it settled (the episode ends on its own, not by the time limit)


def test_flat_task_has_no_obstacle_in_reach(env, mjx_rollout):
    _, state, _ = mjx_rollout
    flat = np.asarray(state.info["task"].kind) == scene.FLAT
    assert np.all(np.asarray(state.info["box_pos"])[flat, 2] < -0.5)


def test_hold_steps_drive_the_joints_with_the_hold_pd_then_hand_over(env, batched):
    """``hold_steps``: the hold PD's action (from the state before each step) replaces the
    policy's for that many steps, with the stage slots at 0, then the policy's applies; the
    MJX env (the hold put into the reset state: only the step compiles again) and the CPU twin
    agree on it."""
    reset, step = batched
    hold, keys, frame = 3, distinct_keys(env), env.frame
    state = reset(keys)
    state = state.replace(info={**state.info, "hold_left": jnp.full(N_ENVS, hold, jnp.int32)})
    actions = fixed_actions()[:hold + 2]
    obs, ctrl, pd = [], [], []
    for a in actions:
        q, qd = np.asarray(state.data.qpos), np.asarray(state.data.qvel)
        pd.append(scripted.hold_action(q[:, frame.act_qadr], qd[:, frame.act_dadr], frame.q_home))
        state = step(state, jnp.broadcast_to(jnp.asarray(a), (N_ENVS, 9)))
        obs.append(np.asarray(state.obs))
        ctrl.append(np.asarray(state.data.ctrl))
    stage = slice(F.slot_start("stage"), F.slot_start("stage") + 3)
    for k, a in enumerate(actions):
        want = pd[k] if k < hold else np.broadcast_to(a, (N_ENVS, 9))
        np.testing.assert_allclose(ctrl[k], want, atol=1e-5, err_msg=f"step {k}")
        assert np.all(obs[k][:, stage].sum(axis=1) == (0.0 if k < hold - 1 else 1.0)), k
    for i in range(2):
        twin = CpuLocustEnv(EnvConfig(hold_steps=hold))
        assert np.all(twin.reset(keys[i])[stage] == 0.0)
        for k, a in enumerate(actions):
            q, qd = twin.data.qpos.copy(), twin.data.qvel.copy()
            o = twin.step(a)[0]
            want = (scripted.hold_action(q[frame.act_qadr], qd[frame.act_dadr], frame.q_home)
                    if k < hold else a)
            np.testing.assert_allclose(twin.data.ctrl, want, atol=1e-9, err_msg=f"twin step {k}")
            assert np.all(np.abs(o - obs[k][i]) <= ATOL), f"env {i}, step {k}"
