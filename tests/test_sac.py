"""SAC: losses against hand computations, the replay ring buffer, and probe tasks it must solve."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env.probes import Bandit, PointMass
from locust_mjx.learn.agents.sac import SAC, SACConfig
from locust_mjx.learn.networks import NetworkConfig, sample_action
from locust_mjx.learn.replay import ReplayBuffer, Transition
from locust_mjx.learn.training import LoopConfig, Trainer


def tiny_sac(obs=3, act=2, **kw):
    return SAC(NetworkConfig(obs, act, (8,), (8,)), SACConfig(batch_size=4, **kw))


def batch(obs=3, act=2):
    rng = np.random.default_rng(0)
    return Transition(obs=jnp.asarray(rng.normal(size=(4, obs)), jnp.float32),
                      action=jnp.asarray(rng.uniform(-1, 1, (4, act)), jnp.float32),
                      reward=jnp.array([1.0, -0.5, 0.25, 2.0]),
                      next_obs=jnp.asarray(rng.normal(size=(4, obs)), jnp.float32),
                      terminated=jnp.array([0.0, 1.0, 0.0, 0.0]),
                      truncated=jnp.array([0.0, 0.0, 1.0, 0.0]))


def test_tanh_gaussian_log_prob_matches_the_formula():
    mean, log_std = jnp.array([[0.3, -1.0]]), jnp.array([[-0.5, 0.2]])
    action, logp = sample_action(mean, log_std, jax.random.PRNGKey(0))
    u = np.arctanh(np.clip(np.asarray(action), -0.999999, 0.999999))
    std = np.exp(np.asarray(log_std))
    gauss = -0.5 * ((u - np.asarray(mean)) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    expected = np.sum(gauss - np.log(1 - np.tanh(u) ** 2), axis=-1)
    np.testing.assert_allclose(np.asarray(logp), expected, rtol=1e-4)


def test_q_loss_bootstraps_truncations_not_terminations():
    sac = tiny_sac(discount=0.9, reward_scale=2.0)
    state = sac.init(jax.random.PRNGKey(1))
    b = batch()
    p = state.params
    q = np.asarray(sac.q.apply(p.q, b.obs, b.action))
    v_next = np.asarray(sac.v.apply(p.v_target, b.next_obs))
    mask = np.array([1.0, 0.0, 1.0, 1.0])  # only the terminated row stops bootstrapping
    target = 2.0 * np.asarray(b.reward) + 0.9 * mask * v_next
    expected = 0.5 * np.mean(np.sum((q - target[:, None]) ** 2, axis=-1))
    assert float(sac.q_loss(p.q, p, b)) == pytest.approx(expected, rel=1e-5)


def test_v_actor_and_alpha_losses_by_hand():
    sac = tiny_sac(init_alpha=0.3)
    state = sac.init(jax.random.PRNGKey(2))
    b, key, p = batch(), jax.random.PRNGKey(3), state.params
    mean, log_std = sac.actor.apply(p.actor, b.obs)
    a, logp = sample_action(mean, log_std, key)
    min_q = np.min(np.asarray(sac.q.apply(p.q, b.obs, a)), axis=-1)
    v = np.asarray(sac.v.apply(p.v, b.obs))
    logp = np.asarray(logp)
    loss, (logp_out, soft_q) = sac.actor_loss(p.actor, p, b, key)
    assert float(loss) == pytest.approx(np.mean(0.3 * logp - min_q), rel=1e-5)
    np.testing.assert_allclose(np.asarray(logp_out), logp, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(soft_q), min_q - 0.3 * logp, rtol=1e-5, atol=1e-6)
    assert float(sac.v_loss(p.v, b, soft_q)) == pytest.approx(
        0.5 * np.mean((v - (min_q - 0.3 * logp)) ** 2), rel=1e-5)
    assert float(sac.alpha_loss(jnp.log(0.3), jnp.asarray(logp))) == pytest.approx(
        -np.log(0.3) * np.mean(logp - 2.0), rel=1e-5)  # target entropy = -action_size = -2


def test_target_v_polyak_and_hard_updates():
    sac = tiny_sac(tau=0.25)
    state = sac.init(jax.random.PRNGKey(4))
    new_v = jax.tree.map(lambda x: x + 1.0, state.params.v)
    mixed = sac.next_target(state.params.v_target, new_v, 1)
    np.testing.assert_allclose(jax.tree.leaves(mixed)[0],
                               jax.tree.leaves(state.params.v_target)[0] + 0.25, rtol=1e-6)
    hard = tiny_sac(hard_update_every=3)
    kept = hard.next_target(state.params.v_target, new_v, 2)
    copied = hard.next_target(state.params.v_target, new_v, 3)
    np.testing.assert_allclose(jax.tree.leaves(kept)[0], jax.tree.leaves(state.params.v_target)[0])
    np.testing.assert_allclose(jax.tree.leaves(copied)[0], jax.tree.leaves(new_v)[0])


def test_replay_wraps_round_and_samples_filled_slots():
    example = Transition(jnp.zeros(1), jnp.zeros(1), jnp.float32(0), jnp.zeros(1), jnp.float32(0),
                         jnp.float32(0))
    buf = ReplayBuffer.create(5, example)
    for start in (0, 3):  # 3 + 3 transitions: the second batch wraps to slots 3, 4, 0
        rows = jnp.arange(start, start + 3, dtype=jnp.float32)
        buf = buf.insert(Transition(rows[:, None], rows[:, None], rows, rows[:, None],
                                    jnp.zeros(3), jnp.zeros(3)))
    assert int(buf.size) == 5 and int(buf.insert_at) == 1
    np.testing.assert_array_equal(np.asarray(buf.data.reward), [5.0, 1.0, 2.0, 3.0, 4.0])
    sample = buf.sample(jax.random.PRNGKey(0), 1000)
    assert set(np.asarray(sample.reward).tolist()) == {1.0, 2.0, 3.0, 4.0, 5.0}
    half = ReplayBuffer.create(10, example).insert(Transition(
        jnp.ones((2, 1)), jnp.ones((2, 1)), jnp.array([7.0, 8.0]), jnp.ones((2, 1)), jnp.zeros(2),
        jnp.zeros(2)))
    assert set(np.asarray(half.sample(jax.random.PRNGKey(1), 200).reward).tolist()) == {7.0, 8.0}


def train(env, episode_length, epochs, loop, **sac_kw):
    sac = SAC(NetworkConfig(env.observation_size, env.action_size, (32, 32), (32, 32)),
              SACConfig(batch_size=64, **sac_kw))
    trainer = Trainer(env, episode_length, sac, loop)
    carry = trainer.prefill(trainer.init(jax.random.PRNGKey(0)))
    for _ in range(epochs):
        carry, metrics = trainer.epoch(carry)
    return sac, carry, metrics


@pytest.mark.timeout(600)
def test_sac_finds_the_bandit_optimum():
    env = Bandit(optimum=0.5)
    sac, carry, _ = train(env, 1, 30, LoopConfig(num_envs=16, steps_per_epoch=20,
                                                 prefill_steps=10, replay_capacity=4096),
                          init_alpha=0.05, actor_lr=1e-3, critic_lr=1e-3)
    obs = jnp.ones((1, 1))
    best = float(sac.act(carry.agent, obs, None, deterministic=True)[0, 0])
    assert best == pytest.approx(0.5, abs=0.1)
    q = float(jnp.min(sac.q.apply(carry.agent.params.q, carry.agent.normalizer(obs),
                                  jnp.array([[0.5]]))))
    assert q == pytest.approx(0.0, abs=0.05)  # Q(s, a*) = r(a*) = 0: the episode ends


@pytest.mark.timeout(600)
def test_sac_drives_the_point_mass_to_its_goal():
    env = PointMass()
    sac, carry, metrics = train(env, 20, 50, LoopConfig(num_envs=16, steps_per_epoch=20,
                                                        updates_per_step=2, prefill_steps=20,
                                                        replay_capacity=20000),
                                discount=0.9, actor_lr=1e-3, critic_lr=1e-3)
    starts = jnp.linspace(-1.0, 1.0, 9)
    returns = []
    for x0 in starts:
        s = env.reset(jax.random.PRNGKey(0)).replace(data=x0, obs=env._obs(x0))
        total = 0.0
        for _ in range(20):
            s = env.step(s, sac.act(carry.agent, s.obs[None], None, deterministic=True)[0])
            total += float(s.reward)
        returns.append((total, env.optimal_return(float(x0))))
        assert float(s.metrics["distance"]) < 0.05
    learned, best = np.array(returns).T
    # within 15% (+0.3) of the optimal return: -10.5 from x = -1 (standing still there: -30),
    # 0 from the goal. The entropy bonus keeps tanh(mean) just short of full speed.
    assert np.all(learned >= 1.15 * best - 0.3), (learned, best)


@pytest.mark.timeout(600)
def test_seeds_vmap_into_one_sweep():
    """Two seeds trained in one vmapped call match the same seeds trained one at a time."""
    env = Bandit()
    sac = SAC(NetworkConfig(1, 1, (8,), (8,)), SACConfig(batch_size=16))
    trainer = Trainer(env, 1, sac, LoopConfig(num_envs=4, steps_per_epoch=5, prefill_steps=4,
                                              replay_capacity=256))
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    swept, _ = trainer.epoch_seeds(trainer.prefill_seeds(trainer.init_seeds(keys)))
    for i in range(2):
        single, _ = trainer.epoch(trainer.prefill(trainer.init(keys[i])))
        for a, b in zip(jax.tree.leaves(single.agent.params),
                        jax.tree.leaves(jax.tree.map(lambda x, i=i: x[i], swept.agent.params)),
                        strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    first = jax.tree.leaves(swept.agent.params.actor)[0]
    assert not np.allclose(first[0], first[1])  # the seeds really differ


def test_normalisation_can_be_switched_off():
    env = Bandit()
    sac = SAC(NetworkConfig(1, 1, (8,), (8,)), SACConfig(batch_size=16, normalize_obs=False))
    trainer = Trainer(env, 1, sac, LoopConfig(num_envs=4, steps_per_epoch=2, prefill_steps=2,
                                              replay_capacity=64))
    carry = trainer.prefill(trainer.init(jax.random.PRNGKey(0)))
    assert float(carry.agent.normalizer.count) == 0.0
