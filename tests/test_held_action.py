"""``LoopConfig.store_held_action``: on a step of the start's hold the replay holds the hold PD's
action (recomputed here from the stored observation), elsewhere the action the policy chose;
off, every row holds the chosen action; a loop without a start hold refuses the option."""

import dataclasses

import jax
import numpy as np
import pytest

from locust_mjx.env import episode, scene
from locust_mjx.env import features as F
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.host_env import HostBatchEnv
from locust_mjx.env.probes import Chain
from locust_mjx.learn.agents.sac import SACConfig
from locust_mjx.learn.host_loop import HostTrainer
from locust_mjx.learn.learners import learner
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.training import LoopConfig, Trainer
from locust_mjx.robot import scripted

HOLD, STEPS, ENVS = 3, 5, 4


def hold_from_obs(obs):
    """The hold PD's action from an observation's joint slots (angles less home, rad; speeds
    scaled by their slot's scale), by the PD law of docs/env.md."""
    scale = dict((name, s) for name, _, s in F.OBS_SLOTS)
    q_rel = obs[..., F.slot_start("joint_pos"):F.slot_start("joint_pos") + 9] / scale["joint_pos"]
    qd = obs[..., F.slot_start("joint_vel"):F.slot_start("joint_vel") + 9] / scale["joint_vel"]
    return np.clip(-scripted.HOLD_KP * q_rel - scripted.HOLD_KD * qd, -1.0, 1.0)


def test_stored_action_is_the_hold_pd_on_held_steps_only():
    model = scene.load_model()
    frame = F.Frame.from_model(model)
    rng = np.random.default_rng(0)
    qpos, qvel = rng.normal(0, 0.1, (2, model.nq)), rng.normal(0, 1.0, (2, model.nv))
    action = rng.uniform(-1, 1, (2, 9))
    out = episode.hold_override(action, qpos, qvel, np.array([2, 0]), frame, np)
    want = np.clip(scripted.HOLD_KP * (frame.q_home - qpos[0, frame.act_qadr])
                   - scripted.HOLD_KD * qvel[0, frame.act_dadr], -1, 1)
    np.testing.assert_allclose(out[0], want)
    np.testing.assert_array_equal(out[1], action[1])  # as chosen: not clipped, not delayed


def replay_actions(store: bool):
    env_cfg = EnvConfig(hold_steps=HOLD, impl="mujoco")
    env = HostBatchEnv(env_cfg, ENVS, threads=1)
    net = NetworkConfig(env.observation_size, env.action_size, (8,), (8,))
    agent = learner("sac").make_agent(net, SACConfig(batch_size=4))
    loop = LoopConfig(num_envs=ENVS, prefill_steps=STEPS, replay_capacity=64,
                      store_held_action=store)
    trainer = HostTrainer(env, agent, loop)
    carry = trainer.prefill(trainer.init(jax.random.PRNGKey(0)))
    data = jax.device_get(carry.buffer.data)
    n = STEPS * ENVS
    return np.asarray(data.obs[:n]).reshape(STEPS, ENVS, -1), np.asarray(data.action[:n]).reshape(
        STEPS, ENVS, -1)


@pytest.mark.timeout(600)
def test_the_replay_holds_the_hold_pd_action_on_held_steps():
    obs, stored = replay_actions(store=True)
    np.testing.assert_allclose(stored[:HOLD], hold_from_obs(obs[:HOLD]), atol=1e-4)
    # after the hold: the prefill's uniform draws, which no PD law gives
    assert not np.allclose(stored[HOLD:], hold_from_obs(obs[HOLD:]), atol=1e-2)
    obs_off, chosen = replay_actions(store=False)
    np.testing.assert_array_equal(obs_off, obs)  # the same keys: the same episodes
    np.testing.assert_array_equal(stored[HOLD:], chosen[HOLD:])
    assert not np.allclose(chosen[:HOLD], hold_from_obs(obs[:HOLD]), atol=1e-2)


def test_a_loop_without_a_start_hold_refuses_the_option():
    env = Chain()
    agent = learner("sac").make_agent(NetworkConfig(env.observation_size, env.action_size,
                                                    (8,), (8,)), SACConfig(batch_size=4))
    with pytest.raises(ValueError, match="store_held_action needs an env with a start hold"):
        Trainer(env, 10, agent, dataclasses.replace(LoopConfig(), store_held_action=True))


@pytest.mark.timeout(600)
def test_the_mjx_training_state_gives_the_same_stored_action():
    """What Trainer._collect calls: the wrapped batch state of the MJX env, just reset (the hold
    under way), then with its hold over."""
    from locust_mjx.env.locust_env import LocustEnv  # noqa: PLC0415
    from locust_mjx.env.wrappers import wrap_for_training  # noqa: PLC0415

    env = wrap_for_training(LocustEnv(EnvConfig(hold_steps=HOLD)), 50)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(1), 2))
    action = np.random.default_rng(1).uniform(-1, 1, (2, 9)).astype(np.float32)
    held = np.asarray(env.stored_action(state, action))
    np.testing.assert_allclose(held, hold_from_obs(np.asarray(state.obs)), atol=1e-4)
    over = state.replace(info={**state.info, "hold_left": 0 * state.info["hold_left"]})
    np.testing.assert_array_equal(np.asarray(env.stored_action(over, action)), action)
