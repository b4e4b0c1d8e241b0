"""The Chain probe: every learner must bootstrap its one reward back over 10 steps.

The Bandit and PointMass probes are solved by a one-step greedy policy; the Chain is not
(:class:`locust_mjx.env.probes.Chain`): SAC with discount 0 or with a frozen target network must fail
it, with everything else as in the run that solves it, and so must DDPG with discount 0 (its
config keeps tau > 0). jca-star is SAC on an env without the SIM, so on a probe it is the SAC
run below. Also here: the transitions the off-policy trainer stores, checked against a hand
simulation (termination versus truncation, and the true last observation of a truncated
episode).
"""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env.probes import Chain
from locust_mjx.learn.agents.a2c import A2C, A2CConfig
from locust_mjx.learn.agents.ddpg import DDPG, DDPGConfig
from locust_mjx.learn.agents.ppo import PPOConfig, PPOPolicy
from locust_mjx.learn.agents.ppo import train as train_ppo
from locust_mjx.learn.agents.sac import SAC, SACConfig
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.onpolicy import OnPolicyConfig, OnPolicyTrainer
from locust_mjx.learn.training import LoopConfig, Trainer

GAMMA = 0.9  # every learner's discount: the optimum (full speed) is worth 5.1, standing 0
EPISODE = 20  # training episodes end here (a truncation): twice the optimal 10 steps
NET = NetworkConfig(1, 1, (32, 32), (32, 32))
# off-policy: 16 envs x 20 steps x 2 updates per epoch; tau 0.05 so that the target, and with it
# the prize's value, moves back along the chain within a few hundred updates. 100 prefill steps
# of uniform actions show the critic both sides of every state before DDPG's actor can saturate
# tanh on an untrained critic's slope (with 20, DDPG at discount 0 reached the goal for 1 seed
# of 4, stuck at a = 1 from its first updates).
OFF_POLICY = LoopConfig(num_envs=16, steps_per_epoch=20, updates_per_step=2, prefill_steps=100,
                        replay_capacity=20_000)
OFF_POLICY_EPOCHS = 20


def greedy_episode(act, x0: float = 0.0, steps: int = EPISODE):
    """Run the deterministic policy ``act`` (batch of obs -> batch of actions) from x0: the steps
    it took to reach the goal (None: it never did) and its discounted return."""
    env = Chain()
    s = env.reset(jax.random.PRNGKey(0)).replace(data=jnp.float32(x0), obs=env.obs(jnp.float32(x0)))
    ret = 0.0
    for t in range(steps):
        s = env.step(s, act(s.obs[None])[0])
        ret += GAMMA**t * float(s.reward)
        if float(s.done):
            return t + 1, ret
    return None, ret


def assert_solves(act):
    """From x = 0 and x = 4 the policy runs to the goal at nearly full speed. The optimum takes
    exactly 10 - x0 steps with a = 1, which a tanh-squashed action only approaches (and SAC's
    entropy keeps it near 0.9), so two more steps are allowed; the discounted return must be
    within 30% of the optimum's (11 steps from 0 at full toll make 82% of it, 12 at 0.9: 72%)."""
    for x0 in (0.0, 4.0):
        took, ret = greedy_episode(act, x0)
        best = Chain().optimal_return(x0, GAMMA)
        assert took is not None and took <= Chain().length - x0 + 2, (x0, took)
        assert ret >= 0.7 * best, (x0, ret, best)


def assert_fails(act):
    """From x = 0 and x = 4 the policy never collects the prize in a training episode (twice the
    optimal 10 steps from 0): its return is the toll it paid, <= 0."""
    for x0 in (0.0, 4.0):
        took, ret = greedy_episode(act, x0)
        assert took is None and ret <= 0.0, (x0, took, ret)


def test_chain_known_answer_by_hand():
    """Full speed from 0 ends at the goal on the 10th step with the closed-form return; standing
    still, or pushing left, earns nothing and never ends."""
    env, gamma = Chain(), GAMMA
    closed = -0.4 * (1 - gamma**10) / (1 - gamma) + gamma**9 * 20.0
    assert env.optimal_return(0.0, gamma) == pytest.approx(closed) == pytest.approx(5.1431, abs=1e-4)
    assert greedy_episode(lambda obs: jnp.ones((1, 1))) == (10, pytest.approx(closed, rel=1e-5))
    for a in (0.0, -1.0):
        assert greedy_episode(lambda obs, a=a: jnp.full((1, 1), a)) == (None, 0.0)


def train_off_policy(agent, seed: int = 0):
    trainer = Trainer(Chain(), EPISODE, agent, OFF_POLICY)
    carry = trainer.prefill(trainer.init(jax.random.PRNGKey(seed)))
    for _ in range(OFF_POLICY_EPOCHS):
        carry, _ = trainer.epoch(carry)
    return trainer, carry


def sac(**kw):
    return SAC(NET, SACConfig(**{"batch_size": 64, "discount": GAMMA, "tau": 0.05, "actor_lr": 1e-3,
                                 "critic_lr": 1e-3, **kw}))


@pytest.mark.timeout(600)
def test_sac_solves_the_chain():
    agent = sac()
    _, carry = train_off_policy(agent)
    assert_solves(lambda obs: agent.act(carry.agent, obs, None, deterministic=True))


@pytest.mark.timeout(600)
@pytest.mark.parametrize("broken", [{"discount": 0.0}, {"tau": 0.0}], ids=["discount0", "frozen"])
def test_sac_fails_the_chain_without_bootstrapping(broken):
    """The run above with one change: discount 0 (Q = the immediate reward, so the toll wins
    everywhere short of the goal) or tau 0 (the target V stays at its initialisation, so Q only
    sees the prize one step before it)."""
    agent = sac(**broken)
    trainer, carry = train_off_policy(agent)
    assert_fails(lambda obs: agent.act(carry.agent, obs, None, deterministic=True))
    frozen = jax.tree.leaves(carry.agent.params.v_target)
    initial = jax.tree.leaves(trainer.init(jax.random.PRNGKey(0)).agent.params.v_target)
    moved = any(not np.array_equal(a, b) for a, b in zip(frozen, initial, strict=True))
    assert moved is ("tau" not in broken)  # tau = 0 really froze it; discount 0 did not


@pytest.mark.timeout(600)
@pytest.mark.parametrize("discount", [GAMMA, 0.0])
def test_ddpg_solves_the_chain_only_with_a_discount(discount):
    """DDPG's config keeps tau > 0, so its frozen-target control is SAC's above."""
    agent = DDPG(NET, DDPGConfig(batch_size=64, discount=discount, tau=0.05, actor_lr=1e-3,
                                 critic_lr=1e-3, exploration_noise=0.3))
    _, carry = train_off_policy(agent)
    check = assert_solves if discount > 0 else assert_fails
    check(lambda obs: agent.act(carry.agent, obs, None, deterministic=True))


@pytest.mark.timeout(600)
def test_a2c_solves_the_chain():
    """10-step rollouts cut episodes anywhere: GAE must bootstrap at each rollout's end."""
    agent = A2C(NET, A2CConfig(discount=GAMMA, actor_lr=1e-3, critic_lr=3e-3, entropy_cost=0.0))
    trainer = OnPolicyTrainer(Chain(), EPISODE, agent, OnPolicyConfig(
        unroll_length=10, rollouts_per_epoch=20), num_envs=32)
    carry = trainer.init(jax.random.PRNGKey(0))
    for _ in range(20):
        carry, _ = trainer.epoch(carry)
    assert_solves(lambda obs: agent.act(carry.agent, obs, None, deterministic=True))


@pytest.mark.timeout(600)
def test_brax_ppo_solves_the_chain():
    """80 updates at learning rate 3e-3: at 1e-3 one seed of 8 had not left x = 0 after 60
    (it got there after 120); at 3e-3 seeds 0-7 all solved it within 80."""
    cfg = PPOConfig(unroll_length=10, batch_size=16, num_minibatches=4, num_evals=1,
                    learning_rate=3e-3, discounting=GAMMA)
    final = train_ppo(Chain(), cfg, NET, EPISODE, 80 * cfg.env_steps_per_update(), 0,
                      lambda step, state: None, num_envs=16)
    assert_solves(lambda obs: PPOPolicy(NET).act(final, obs, None, deterministic=True))


# --- the transitions the off-policy trainer stores ------------------------------------------------
class PushRight:
    """An agent that always acts a = 1 and never learns: every transition it stores can be worked
    out by hand from its episode's start. The trainer collects with it exactly as with SAC."""

    net = NetworkConfig(1, 1)
    cfg = SimpleNamespace(normalize_obs=False, batch_size=1)

    def init(self, key):
        return jnp.zeros(())

    def act(self, state, obs, key, deterministic=False):
        return jnp.ones((obs.shape[0], 1))


def hand_transitions(obs, limit: int, length: int = 10):
    """Rows (obs, next_obs, reward, terminated, truncated, step in the episode) of one env that
    pushes right, worked out from its stored observations ``obs`` alone: only an episode's start
    is read from them (the first row, and the row after each end that this function finds: the
    auto-reset draws it at random). An episode ends at the goal (terminated) or after ``limit``
    steps (truncated, unless it reached the goal on that very step). Observations are
    x / length, rewards Chain's defaults: -0.4 a step at a = 1, +20 at the goal."""
    rows, x, t = [], length * obs[0], 0
    for i in range(len(obs)):
        nx, t = x + 1.0, t + 1
        reached = nx >= length
        rows.append((x / length, nx / length, 20.0 * reached - 0.4, float(reached),
                     float(t == limit and not reached), t))
        if i + 1 < len(obs):
            x, t = (length * obs[i + 1], 0) if reached or t == limit else (nx, t)
    return np.array(rows).T


def test_replay_holds_true_terminations_truncations_and_last_observations():
    """Prefill 8 envs for 30 steps of 6-step episodes, then replay each env by hand from the
    episode starts the trainer drew: every stored row must match. Starts in [4, 5) reach the
    goal on the 6th step, the time limit: a termination, not a truncation. A truncated row's
    next observation is the episode's last, x0 + 6, and not the first of the episode the
    auto-reset began."""
    num_envs, steps, limit = 8, 30, 6
    trainer = Trainer(Chain(), limit, PushRight(), LoopConfig(
        num_envs=num_envs, steps_per_epoch=1, prefill_steps=steps,
        replay_capacity=num_envs * steps))
    carry = trainer.prefill_policy(trainer.init(jax.random.PRNGKey(3)))
    assert int(carry.buffer.size) == num_envs * steps
    d = jax.tree.map(lambda x: np.asarray(x).reshape(steps, num_envs, *x.shape[1:]),
                     carry.buffer.data)  # rows are written step by step, all envs at once
    seen = {"terminated": 0, "truncated": 0, "terminated_at_limit": 0}
    for e in range(num_envs):
        obs = d.obs[:, e, 0]
        *expected, t = hand_transitions(obs, limit)
        got = [obs, d.next_obs[:, e, 0], d.reward[:, e], d.terminated[:, e], d.truncated[:, e]]
        for name, want, have in zip(("obs", "next_obs", "reward", "terminated", "truncated"),
                                    expected, got, strict=True):
            np.testing.assert_allclose(have, want, rtol=1e-5, atol=1e-6, err_msg=f"env {e} {name}")
        trunc = expected[4][:-1] > 0
        assert np.all(np.abs(d.next_obs[:-1, e, 0][trunc] - obs[1:][trunc]) > 1e-3)  # not reset
        seen["terminated"] += int(expected[3].sum())
        seen["truncated"] += int(expected[4].sum())
        seen["terminated_at_limit"] += int(np.sum(expected[3] * (t == limit)))
    assert min(seen.values()) > 0, seen  # each kind of end happened, so each was checked
    np.testing.assert_array_equal(d.action, 1.0)
