"""The categorical (C51-style) critic of SAC (``SACConfig.distributional``): the projection
against hand computations and a plain-loop reference, the Q and V targets it builds, an update
that learns on a fixed batch, the Chain probe solved with it, and that it is off by default and
reachable from the command line and from a sweep."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tyro
from test_probe_chain import assert_fails, assert_solves, sac, train_off_policy

from locust_mjx.env.probes import Bandit
from locust_mjx.learn.agents.sac import SAC, SACConfig, SACParams, categorical_projection
from locust_mjx.learn.networks import NetworkConfig, sample_action
from locust_mjx.learn.replay import Transition
from locust_mjx.learn.training import LoopConfig, Trainer
from locust_mjx.run.config import PRESETS, SMOKE
from locust_mjx.run.sweep import apply, joint_epoch, parse_items

# five atoms on [-1, 1]: -1, -0.5, 0, 0.5, 1 (spacing 0.5)
ATOMS5 = dict(distributional=True, num_atoms=5, v_min=-1.0, v_max=1.0)
ROOT = Path(__file__).resolve().parents[1]
CHAIN_ATOMS = dict(distributional=True, num_atoms=51, v_min=-10.0, v_max=30.0)
NEXT = [0.1, 0.2, 0.3, 0.4, 0.0]  # V_target(s')'s distribution in the hand computations


def np_project(locations, probs, v_min, v_max, n):
    """The C51 projection as a plain loop with floor and ceil, one mass at a time."""
    delta = (v_max - v_min) / (n - 1)
    out = np.zeros(n)
    for loc, p in zip(np.ravel(locations), np.ravel(probs), strict=True):
        b = (min(max(loc, v_min), v_max) - v_min) / delta
        lo, hi = int(np.floor(b)), int(np.ceil(b))
        if lo == hi:
            out[lo] += p
        else:
            out[lo] += p * (hi - b)
            out[hi] += p * (b - lo)
    return out


def project5(locations, probs=None):
    locations = jnp.asarray(locations, jnp.float32)
    probs = jnp.ones_like(locations) if probs is None else jnp.asarray(probs, jnp.float32)
    return np.asarray(categorical_projection(locations, probs, -1.0, 1.0, 5))


def test_projection_by_hand():
    # single masses: on an atom, between two, beyond either end, on an end
    np.testing.assert_allclose(project5([[0.5], [0.2], [3.0], [-7.0], [-1.0]]), [
        [0, 0, 0, 1, 0], [0, 0, 0.6, 0.4, 0], [0, 0, 0, 0, 1], [1, 0, 0, 0, 0], [1, 0, 0, 0, 0]],
        atol=1e-6)
    # r + gamma z for r = 0.1, gamma = 0.5 under NEXT: the masses at -0.4, -0.15, 0.1, 0.35 go
    # 0.08 + 0.02, 0.06 + 0.14, 0.24 + 0.06 and 0.12 + 0.28 to atoms (1, 2), (1, 2), (2, 3), (2, 3)
    row = project5([0.1 + 0.5 * np.linspace(-1, 1, 5)], [NEXT])
    np.testing.assert_allclose(row, [[0, 0.14, 0.52, 0.34, 0]], atol=1e-6)


def v_target_of(sac_, params: SACParams, probs):
    """``params`` with a target V whose distribution is ``probs`` for every observation: a zero
    last kernel and the log-probabilities as its bias."""
    vt = jax.tree.map(jnp.copy, params.v_target)
    last = vt["params"]["MLP_0"]["Dense_1"]
    last["kernel"] = jnp.zeros_like(last["kernel"])
    last["bias"] = jnp.log(jnp.asarray(probs, jnp.float32))
    return params.replace(v_target=vt)


def batch(reward, terminated, discount=None, obs=3, act=2):
    rng = np.random.default_rng(0)
    n = len(reward)
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Transition(obs=f(rng.normal(size=(n, obs))), action=f(rng.uniform(-1, 1, (n, act))),
                      reward=f(reward), next_obs=f(rng.normal(size=(n, obs))),
                      terminated=f(terminated), truncated=f(np.zeros(n)),
                      discount=None if discount is None else f(discount))


def test_q_target_by_hand_with_per_row_discounts_and_a_terminal_row():
    """reward_scale 2 and the rows' own discounts (an n-step batch); a terminated row is one mass
    at its scaled reward, whatever its discount; a target below the support piles on its end."""
    agent = SAC(NetworkConfig(3, 2, (4,), (4,)), SACConfig(batch_size=4, reward_scale=2.0, **ATOMS5))
    params = v_target_of(agent, agent.init(jax.random.PRNGKey(0)).params, NEXT)
    b = batch(reward=[0.05, 0.15, 0.375, -2.0], terminated=[0, 1, 0, 0],
              discount=[0.5, 0.9, 0.5, 0.9])
    got = np.asarray(agent.q_target_probs(params, b))
    want = [[0, 0.14, 0.52, 0.34, 0],        # 0.1 + 0.5 z, as in test_projection_by_hand
            [0, 0, 0.4, 0.6, 0],             # terminal: all at 0.3
            [0, 0, 0.05, 0.40, 0.55],        # 0.75 + 0.5 z: 0.25, 0.5, 0.75, 1.0 (1.25 has no mass)
            [1, 0, 0, 0, 0]]                 # -4 + 0.9 z: all below -1
    np.testing.assert_allclose(got, want, atol=1e-6)
    # the Q loss is the twin heads' cross-entropy to it
    logits = np.asarray(agent.q.apply(params.q, b.obs, b.action), np.float64)
    assert logits.shape == (4, 2, 5)
    log_p = logits - np.log(np.sum(np.exp(logits), axis=-1, keepdims=True))
    ce = -np.sum(np.asarray(want)[:, None, :] * log_p, axis=-1)
    assert float(agent.q_loss(params.q, params, b)) == pytest.approx(np.mean(np.sum(ce, -1)),
                                                                     rel=1e-5)
    # the default discount where the batch brings none (one-step returns)
    one = agent.q_target_probs(params, batch([0.05], [0]))
    np.testing.assert_allclose(np.asarray(one)[0], np_project(
        0.1 + agent.cfg.discount * np.linspace(-1, 1, 5), NEXT, -1, 1, 5), atol=1e-6)


def test_projection_conserves_mass_and_the_clipped_mean():
    rng = np.random.default_rng(3)
    v_min, v_max, n = -10.0, 10.0, 21
    locations = rng.uniform(-15, 15, (64, 7)).astype(np.float32)
    locations[:8] = np.round(locations[:8])  # some masses exactly on atoms
    probs = rng.dirichlet(np.ones(7), 64).astype(np.float32)
    got = np.asarray(categorical_projection(locations, probs, v_min, v_max, n))
    assert np.all(got >= 0)
    np.testing.assert_allclose(got.sum(-1), 1.0, atol=1e-5)
    support = np.linspace(v_min, v_max, n)
    np.testing.assert_allclose(got @ support, np.sum(probs * np.clip(locations, v_min, v_max), -1),
                               atol=1e-4)
    for i in range(0, 64, 9):  # and row by row, the plain loop
        np.testing.assert_allclose(got[i], np_project(locations[i], probs[i], v_min, v_max, n),
                                   atol=1e-5)
    # a single mass inside the support keeps its value; outside, it lands on the end
    target = np.array([-9.99, -3.3, 0.0, 4.25, 9.5, 12.0, -40.0], np.float32)
    mass = np.asarray(categorical_projection(target[:, None], np.ones((7, 1)), v_min, v_max, n))
    np.testing.assert_allclose(mass @ support, np.clip(target, v_min, v_max), atol=1e-5)
    # the support itself under any probabilities projects to those probabilities
    np.testing.assert_allclose(np.asarray(categorical_projection(
        np.broadcast_to(support, (64, n)), got, v_min, v_max, n)), got, atol=1e-6)


def test_v_target_is_the_lower_head_shifted_by_the_entropy_term():
    agent = SAC(NetworkConfig(3, 2, (4,), (4,)), SACConfig(batch_size=2, **ATOMS5))
    q_probs = jnp.asarray([[[0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.5, 0.5, 0.0, 0.0]],   # means 0.5, -0.25
                           [[0.2, 0.2, 0.2, 0.2, 0.2], [0.0, 0.0, 0.0, 0.0, 1.0]]])  # 0, 1
    q_heads = q_probs @ agent.support
    logp = jnp.asarray([-1.0, 2.0])
    log_alpha = jnp.log(0.1)  # so the shifts are +0.1 and -0.2
    got = np.asarray(agent.soft_value_probs(q_probs, q_heads, logp, log_alpha))
    # row 1: head 2's masses at -0.5 and 0 move to -0.4 and 0.1; row 2: head 1's five masses of
    # 0.2 move to -1.2 (onto -1), -0.7, -0.2, 0.3, 0.8, each splitting 0.08 down and 0.12 up
    np.testing.assert_allclose(got, [[0, 0.4, 0.5, 0.1, 0], [0.28, 0.2, 0.2, 0.2, 0.12]],
                               atol=1e-6)
    # the actor sees the lower mean less alpha log pi, as the scalar critic's actor does
    state = agent.init(jax.random.PRNGKey(1))
    b = batch([0.0, 0.0], [0, 0])
    loss, (lp, v_target) = agent.actor_loss(state.params.actor, state.params, b,
                                            jax.random.PRNGKey(2))
    mean, log_std = agent.actor.apply(state.params.actor, b.obs)
    action, _ = sample_action(mean, log_std, jax.random.PRNGKey(2))
    q = np.min(np.asarray(agent.q_values(state.params.q, b.obs, action)), -1)
    assert float(loss) == pytest.approx(-np.mean(q - 0.1 * np.asarray(lp)), rel=1e-5, abs=1e-6)
    assert v_target.shape == (2, 5)
    np.testing.assert_allclose(np.asarray(v_target).sum(-1), 1.0, atol=1e-6)


def test_off_by_default_and_its_layout_differs_only_in_the_last_layers():
    default = SACConfig()
    assert (default.distributional, default.num_atoms) == (False, 101)
    assert default.v_min < 0 < default.v_max
    net = NetworkConfig(3, 2, (4,), (6,))
    plain, cat = (SAC(net, SACConfig(**kw)).init(jax.random.PRNGKey(0)) for kw in ({}, ATOMS5))
    assert jax.tree.structure(plain) == jax.tree.structure(cat)
    paths = jax.tree_util.tree_leaves_with_path(plain.params)
    differ = {jax.tree_util.keystr(k) for (k, a), b in zip(paths, jax.tree.leaves(cat.params),
                                                           strict=True) if a.shape != b.shape}
    assert differ == {f".{net_}['params']['MLP_{i}']['Dense_1']['{leaf}']"
                      for net_, i in (("q", 0), ("q", 1), ("v", 0), ("v_target", 0))
                      for leaf in ("kernel", "bias")}
    assert plain.params.q["params"]["MLP_0"]["Dense_1"]["bias"].shape == (1,)  # as before
    b = batch([1.0, 0.0], [0, 0])
    agent = SAC(net, SACConfig())
    assert agent.q.apply(plain.params.q, b.obs, b.action).shape == (2, 2)
    np.testing.assert_array_equal(agent.q_values(plain.params.q, b.obs, b.action),
                                  agent.q.apply(plain.params.q, b.obs, b.action))
    assert SAC(net, SACConfig(**ATOMS5)).v_value(cat.params.v, b.obs).shape == (2,)


@pytest.mark.parametrize("bad, message", [
    (dict(num_atoms=1), "SACConfig.num_atoms = 1 must be >= 2"),
    (dict(v_min=5.0, v_max=5.0), "SACConfig.v_min = 5.0 must be below v_max = 5.0"),
    (dict(v_max=float("inf")), "SACConfig.v_max = inf must be finite"),
    (dict(v_min=float("nan")), "SACConfig.v_min = nan must be finite"),
])
def test_bad_settings_are_named_in_one_line(bad, message):
    with pytest.raises(ValueError) as err:
        SACConfig(distributional=True, **bad)
    assert str(err.value) == message


def test_an_update_lowers_the_critic_loss_on_a_fixed_batch():
    """tau 0 freezes the target V, so the Q target stays put while 60 updates fit it: the
    cross-entropy's excess over its floor (the target's own entropy, twice) must halve."""
    agent = SAC(NetworkConfig(3, 2, (16,), (16,)), SACConfig(
        batch_size=4, tau=0.0, critic_lr=3e-3, distributional=True, num_atoms=11, v_min=-3.0,
        v_max=3.0))
    state = agent.init(jax.random.PRNGKey(4))
    b = batch([1.0, -0.5, 0.25, 2.0], [0, 1, 0, 0])
    state = state.replace(normalizer=state.normalizer.update(b.obs))
    norm = b.replace(obs=state.normalizer(b.obs), next_obs=state.normalizer(b.next_obs))
    target = np.asarray(agent.q_target_probs(state.params, norm), np.float64)
    floor = -2 * np.mean(np.sum(target * np.log(np.where(target > 0, target, 1.0)), -1))

    def excess(s):
        return float(agent.q_loss(s.params.q, s.params, norm)) - floor

    before = excess(state)
    update = jax.jit(agent.update)
    for i in range(60):
        state, metrics = update(state, b, jax.random.PRNGKey(100 + i))
    assert all(np.isfinite(float(v)) for v in metrics.values())
    assert excess(state) < 0.5 * before, (before, excess(state))


@pytest.mark.timeout(600)
def test_sac_with_the_categorical_critic_solves_the_chain():
    """The Chain probe (tests/test_probe_chain.py: its prize must be bootstrapped back over 10
    steps) with the run that solves it there, the critics categorical on [-10, 30]: the prize
    (20) and the toll sum (-4) with room for the entropy term."""
    agent = sac(**CHAIN_ATOMS)
    _, carry = train_off_policy(agent)
    assert_solves(lambda obs: agent.act(carry.agent, obs, None, deterministic=True))


@pytest.mark.timeout(600)
@pytest.mark.parametrize("broken", [{"discount": 0.0}, {"tau": 0.0}], ids=["discount0", "frozen"])
def test_the_categorical_critic_fails_the_chain_without_bootstrapping(broken):
    """The run above with discount 0 or a frozen target V must fail, as the scalar critic's
    does: the prize reaches the start only through the projected bootstrap (the run above
    solved the Chain for seeds 0-3, and each of these failed it for seeds 0-3)."""
    agent = sac(**CHAIN_ATOMS, **broken)
    _, carry = train_off_policy(agent)
    assert_fails(lambda obs: agent.act(carry.agent, obs, None, deterministic=True))


def test_a_sweep_takes_it_and_compiles_both_in_one_epoch():
    """``--sweep sac.distributional=false,true``: the setting parses as booleans, each variant's
    config has it, and the two differently shaped critics train side by side in one joint
    epoch, each as it would alone."""
    variants = parse_items(("sac.distributional=false,true",))
    assert variants == [{"sac.distributional": False}, {"sac.distributional": True}]
    assert [apply(SMOKE, v).sac.distributional for v in variants] == [False, True]
    with pytest.raises(ValueError, match="expected a value like"):
        apply(SMOKE, {"sac.distributional": 1})
    env = Bandit()
    trainers = [Trainer(env, 1, SAC(NetworkConfig(1, 1, (8,), (8,)), SACConfig(
        batch_size=8, distributional=on, num_atoms=11, v_min=-2.0, v_max=1.0)), LoopConfig(
        num_envs=4, steps_per_epoch=3, prefill_steps=4, replay_capacity=64)) for on in (False, True)]
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    starts = [t.prefill(t.init(k)) for t, k in zip(trainers, keys, strict=True)]
    joint = joint_epoch(trainers)(tuple(jax.tree.map(jnp.copy, c) for c in starts))
    for t, start, (carry, _) in zip(trainers, starts, joint, strict=True):
        alone, _ = t.epoch(start)
        for a, c in zip(jax.tree.leaves(alone), jax.tree.leaves(carry), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(c))
    assert carry.agent.params.q["params"]["MLP_0"]["Dense_1"]["bias"].shape == (11,)


def test_train_py_takes_the_options_and_names_a_bad_one_in_one_line(tmp_path):
    cfg = tyro.extras.overridable_config_cli(PRESETS, args=[
        "fast", "--sac.distributional", "--sac.num-atoms", "51", "--sac.v-min", "-20",
        "--sac.v-max", "80"])
    assert (cfg.sac.distributional, cfg.sac.num_atoms, cfg.sac.v_min, cfg.sac.v_max) == (
        True, 51, -20.0, 80.0)
    assert dataclasses.replace(cfg.sac, num_atoms=101, v_min=-100.0, v_max=200.0) == PRESETS[
        "fast"][1].sac
    proc = subprocess.run([sys.executable, "train.py", "smoke", "--run-dir", str(tmp_path / "r"),
                           "--sac.distributional", "--sac.v-min", "3", "--sac.v-max", "1"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "train.py: SACConfig.v_min = 3.0 must be below v_max = 1.0"]
