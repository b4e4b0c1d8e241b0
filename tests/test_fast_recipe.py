"""The pieces of the fast from-scratch recipe (the ``fast`` preset), each against a hand
computation: LayerNorm critics, n-step returns in the replay, the actor's moving average for
evaluation and export; and that each is off by default."""

import dataclasses
import json
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env

from locust_mjx.core.serialize import from_json, to_json
from locust_mjx.env.locust_env import State
from locust_mjx.evaluate import mjx as mjx_eval
from locust_mjx.learn.agents.sac import SAC, SACConfig, SACParams
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.policy import Policy
from locust_mjx.learn.replay import NStepWindow, ReplayBuffer, Transition
from locust_mjx.learn.training import LoopConfig, Trainer
from locust_mjx.run.config import GPU, PRESETS, TrainConfig
from locust_mjx.run.run import Run

GAMMA = 0.9


def tiny_sac(**kw):
    return SAC(NetworkConfig(3, 2, (4,), (5,)), SACConfig(batch_size=4, **kw))


def batch(discount=None):
    rng = np.random.default_rng(0)
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Transition(obs=f(rng.normal(size=(4, 3))), action=f(rng.uniform(-1, 1, (4, 2))),
                      reward=f([1.0, -0.5, 0.25, 2.0]), next_obs=f(rng.normal(size=(4, 3))),
                      terminated=f([0.0, 1.0, 0.0, 0.0]), truncated=f([0.0, 0.0, 1.0, 0.0]),
                      discount=None if discount is None else f(discount))


def leaves(tree):
    return [np.asarray(x, np.float64) for x in jax.tree.leaves(tree)]


# --- LayerNorm critics -----------------------------------------------------------------------

def np_swish(x):
    return x / (1.0 + np.exp(-x))


def np_layer_norm(h, scale, bias, eps=1e-6):
    mean = h.mean(axis=-1, keepdims=True)
    var = ((h - mean) ** 2).mean(axis=-1, keepdims=True)
    return (h - mean) / np.sqrt(var + eps) * scale + bias


def np_mlp(p, x):
    """One hidden layer: Dense, LayerNorm, swish, Dense."""
    h = x @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"]
    h = np_swish(np_layer_norm(h, p["LayerNorm_0"]["scale"], p["LayerNorm_0"]["bias"]))
    return h @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"]


def test_layer_norm_critics_by_hand():
    sac = tiny_sac(critic_layer_norm=True)
    params = sac.init(jax.random.PRNGKey(0)).params
    for mlp in (params.v["params"]["MLP_0"], params.q["params"]["MLP_0"],
                params.q["params"]["MLP_1"]):
        assert set(mlp) == {"Dense_0", "LayerNorm_0", "Dense_1"}
        assert {k: v.shape for k, v in mlp["LayerNorm_0"].items()} == {"scale": (5,), "bias": (5,)}
    assert "LayerNorm_0" not in str(jax.tree_util.tree_structure(params.actor))
    # off (the default): the parameters of every earlier run, Dense layers only
    plain = tiny_sac().init(jax.random.PRNGKey(0)).params
    assert set(plain.v["params"]["MLP_0"]) == {"Dense_0", "Dense_1"}

    # a scale and bias away from their initial 1 and 0, so that the hand computation sees them
    rng = np.random.default_rng(1)
    rand = lambda tree: jax.tree.map(  # noqa: E731
        lambda x: np.asarray(rng.normal(size=x.shape), np.float32), tree)
    v_params, q_params = rand(params.v), rand(params.q)
    obs = rng.normal(size=(6, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, (6, 2)).astype(np.float32)
    np.testing.assert_allclose(np.asarray(sac.v.apply(v_params, obs)),
                               np_mlp(v_params["params"]["MLP_0"], obs)[:, 0], rtol=1e-5, atol=1e-5)
    x = np.concatenate([obs, act], axis=-1)
    expected = np.concatenate([np_mlp(q_params["params"][f"MLP_{i}"], x) for i in (0, 1)], axis=-1)
    np.testing.assert_allclose(np.asarray(sac.q.apply(q_params, obs, act)), expected, rtol=1e-5,
                               atol=1e-5)


# --- n-step returns --------------------------------------------------------------------------

def hand_nstep(one, n, gamma):
    """The n-step transitions by a plain loop over per-step lists ``one[t][e]`` (dicts of one-step
    fields), for every start whose n steps have all happened; one dict per (start, env), in
    replay order."""
    rows = []
    for s in range(len(one) - n + 1):
        for e in range(len(one[s])):
            total, scale = 0.0, 1.0
            for k in range(n):
                step = one[s + k][e]
                total += scale * step["reward"]
                scale *= gamma
                if step["terminated"] or step["truncated"]:
                    break
            rows.append({"obs": one[s][e]["obs"], "action": one[s][e]["action"], "reward": total,
                         "next_obs": step["next_obs"], "terminated": step["terminated"],
                         "truncated": step["truncated"], "discount": scale})
    return rows


def check_rows(data: Transition, rows):
    for i, row in enumerate(rows):
        for name, value in row.items():
            np.testing.assert_allclose(np.asarray(getattr(data, name)[i]), value, rtol=1e-6,
                                       atol=1e-6, err_msg=f"row {i}, {name}")


def test_nstep_window_on_a_scripted_sequence():
    """2 envs, 8 steps, n = 3: a termination inside a window, a truncation, two episodes ending
    one after the other, an end at the last step; each ended step's next_obs is the final
    observation (negative), not the next step's reset one."""
    n, T = 3, 8
    rewards = [[1, 10], [2, 20], [3, 30], [4, 40], [5, 50], [6, 60], [7, 70], [8, 80]]
    term = {(2, 0), (0, 1), (1, 1), (7, 1)}
    trunc = {(5, 0), (4, 1)}
    one = [[{"obs": [100.0 * e + t], "action": [0.5 * t - e], "reward": float(rewards[t][e]),
             "next_obs": [-(100.0 * e + t + 1) if (t, e) in term | trunc else 100.0 * e + t + 1],
             "terminated": float((t, e) in term), "truncated": float((t, e) in trunc)}
            for e in range(2)] for t in range(T)]

    def step_tr(t):
        return Transition(**{k: jnp.asarray([one[t][e][k] for e in range(2)], jnp.float32)
                             for k in one[0][0]})

    @jax.jit
    def push(window, buffer, tr):
        window, out, valid = window.push(tr, GAMMA)
        return window, buffer.insert(out, valid)

    window = NStepWindow.create(n, jax.tree.map(jnp.zeros_like, step_tr(0)))
    buffer = ReplayBuffer.create(16, jax.tree.map(lambda x: x[0], step_tr(0)).replace(
        discount=jnp.float32(0)))
    for t in range(T):
        window, buffer = push(window, buffer, step_tr(t))
        if t < n - 1:  # no complete window yet: nothing written
            assert int(buffer.size) == 0 and int(buffer.insert_at) == 0
    rows = hand_nstep(one, n, GAMMA)
    assert int(buffer.size) == len(rows) == (T - n + 1) * 2
    # the script covers full windows, cut ones, and a termination right at a window's start
    assert sorted({round(r["discount"], 9) for r in rows}) == [round(GAMMA**m, 9) for m in (3, 2, 1)]
    check_rows(buffer.data, rows)
    # a masked write changes nothing, even in a full ring
    full = ReplayBuffer(buffer.data, buffer.insert_at, jnp.int32(16))
    kept = full.insert(jax.tree.map(lambda x: x[:2] + 1.0, buffer.data), jnp.bool_(False))
    assert int(kept.insert_at) == int(full.insert_at) and int(kept.size) == 16
    for a, b in zip(jax.tree.leaves(kept.data), jax.tree.leaves(full.data), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


class Steps(Env):
    """obs (steps into the episode, a draw at reset); reward 1 + t + a at the step's t; a > 0.5
    terminates. With uniform actions in [-1, 1] a quarter of the steps terminate, and a time
    limit of 4 truncates the rest."""

    observation_size = property(lambda self: 2)
    action_size = property(lambda self: 1)
    backend = property(lambda self: "probe")

    def reset(self, rng):
        k_u, k_next = jax.random.split(rng)
        zero = jnp.float32(0)
        return State(data=zero, obs=jnp.stack([zero, jax.random.uniform(k_u)]), reward=zero,
                     done=zero, metrics={}, info={"rng": k_next})

    def step(self, state, action):
        t = state.data + 1.0
        return state.replace(data=t, obs=state.obs.at[0].set(t), reward=t + action[0],
                             done=(action[0] > 0.5).astype(jnp.float32))


STEPS = 12


@pytest.fixture(scope="module")
def rollouts():
    """The same prefill (2 envs, 12 steps of uniform actions) with n_step 1 and 3."""
    sac = SAC(NetworkConfig(2, 1, (4,), (4,)), SACConfig(batch_size=4, discount=GAMMA))
    out = {}
    for n in (1, 3):
        trainer = Trainer(Steps(), 4, sac, LoopConfig(num_envs=2, prefill_steps=STEPS,
                                                      replay_capacity=64, n_step=n))
        start = trainer.init(jax.random.PRNGKey(3))
        out[n] = (trainer, start, trainer.prefill(jax.tree.map(jnp.copy, start)))
    return out


def test_one_step_replay_is_the_env_rollout(rollouts):
    """n_step 1: today's carry and replay layout, and its rows are the wrapped env's own steps
    (obs, action, reward, the true last obs, terminated = done and not truncated, truncated)."""
    trainer, start, carry = rollouts[1]
    assert carry.nstep is None and carry.buffer.data.discount is None
    assert len(jax.tree.leaves(carry.buffer.data)) == 6
    data = jax.device_get(carry.buffer.data)
    assert int(carry.buffer.size) == 2 * STEPS
    step = jax.jit(trainer.env.step)
    s, seen = start.env_state, set()
    for t in range(STEPS):
        rows = slice(2 * t, 2 * t + 2)
        ns = step(s, jnp.asarray(data.action[rows]))
        trunc, done = np.asarray(ns.info["truncation"]), np.asarray(ns.done)
        np.testing.assert_array_equal(data.obs[rows], np.asarray(s.obs))
        np.testing.assert_array_equal(data.reward[rows], np.asarray(ns.reward))
        np.testing.assert_array_equal(data.next_obs[rows], np.asarray(ns.info["last_obs"]))
        np.testing.assert_array_equal(data.terminated[rows], done * (1 - trunc))
        np.testing.assert_array_equal(data.truncated[rows], trunc)
        seen |= {"terminated"} if np.any(done * (1 - trunc)) else set()
        seen |= {"truncated"} if np.any(trunc) else set()
        s = ns
    assert seen == {"terminated", "truncated"}  # the rollout has both kinds of end


def test_nstep_replay_matches_a_hand_loop_over_the_one_step_rollout(rollouts):
    _, _, one_carry = rollouts[1]
    _, _, carry = rollouts[3]
    d = jax.device_get(one_carry.buffer.data)
    one = [[{"obs": d.obs[2 * t + e], "action": d.action[2 * t + e],
             "reward": float(d.reward[2 * t + e]), "next_obs": d.next_obs[2 * t + e],
             "terminated": float(d.terminated[2 * t + e]),
             "truncated": float(d.truncated[2 * t + e])} for e in range(2)] for t in range(STEPS)]
    rows = hand_nstep(one, 3, GAMMA)
    assert int(carry.buffer.size) == len(rows) == 2 * (STEPS - 2)
    assert len({round(r["discount"], 6) for r in rows}) > 1  # some windows were cut
    check_rows(jax.device_get(carry.buffer.data), rows)
    assert int(carry.nstep.filled) == 3  # the last 2 steps' starts wait in the carry


def test_q_target_uses_each_rows_discount():
    sac = tiny_sac(discount=0.9, reward_scale=2.0)
    p = sac.init(jax.random.PRNGKey(1)).params
    b = batch(discount=[0.9, 0.81, 0.729, 0.9])
    q = np.asarray(sac.q.apply(p.q, b.obs, b.action))
    v_next = np.asarray(sac.v.apply(p.v_target, b.next_obs))
    target = 2.0 * np.asarray(b.reward) + np.array([0.9, 0.0, 0.729, 0.9]) * v_next
    expected = 0.5 * np.mean(np.sum((q - target[:, None]) ** 2, axis=-1))
    assert float(sac.q_loss(p.q, p, b)) == pytest.approx(expected, rel=1e-5)


# --- the actor's moving average --------------------------------------------------------------

@pytest.fixture(scope="module")
def ema_run():
    """Three updates of a SAC keeping an EMA of its actor (with LayerNorm critics, so that an
    update through them runs too), and the actor after each."""
    sac = tiny_sac(ema_decay=0.9, critic_layer_norm=True)
    state = sac.init(jax.random.PRNGKey(5))
    state = state.replace(normalizer=state.normalizer.update(batch().obs))
    update = jax.jit(sac.update)
    actors = [state.params.actor]
    for i in range(3):
        state, metrics = update(state, batch(), jax.random.PRNGKey(20 + i))
        actors.append(state.params.actor)
    assert all(np.isfinite(float(v)) for v in metrics.values())
    return sac, state, actors


def test_actor_ema_over_three_steps_by_hand(ema_run):
    _, state, actors = ema_run
    ema = leaves(actors[0])  # the average starts at the initial actor
    for actor in actors[1:]:
        ema = [0.9 * e + 0.1 * a for e, a in zip(ema, leaves(actor), strict=True)]
    for got, want in zip(leaves(state.params.actor_ema), ema, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    assert not np.allclose(leaves(actors[3])[0], leaves(actors[0])[0])  # the actor did move
    # off (the default): no average, the parameters of every earlier run
    assert type(tiny_sac().init(jax.random.PRNGKey(5)).params) is SACParams


def test_evaluation_and_export_use_the_ema(ema_run, tmp_path, monkeypatch):
    sac, state, _ = ema_run
    obs = jnp.asarray(np.random.default_rng(2).normal(size=(5, 3)), jnp.float32)
    want = np.tanh(np.asarray(sac.actor.apply(state.params.actor_ema, state.normalizer(obs))[0]))
    learner = np.tanh(np.asarray(sac.actor.apply(state.params.actor, state.normalizer(obs))[0]))
    assert not np.allclose(want, learner, atol=1e-4)
    # the in-training evaluation: the act that it hands to the episodes
    monkeypatch.setattr(mjx_eval, "episode_ends", lambda env, act, *a: act(obs))
    np.testing.assert_allclose(np.asarray(mjx_eval.greedy_episode_ends(None, sac, state, None, None, 1)),
                               want, rtol=1e-5, atol=1e-6)
    # the exported policy (Run.export on a stand-in run: a directory, network and env config)
    run = SimpleNamespace(run_dir=tmp_path, net=sac.net, cfg=SimpleNamespace(env=sac.net))
    Run.export(run, SimpleNamespace(agent=state))
    policy = Policy(tmp_path / "policy")
    for got, ema in zip(leaves(policy.params["actor"]), leaves(state.params.actor_ema), strict=True):
        np.testing.assert_array_equal(got, ema)
    np.testing.assert_allclose(policy(np.asarray(obs)), want, rtol=1e-5, atol=1e-6)


# --- the preset ------------------------------------------------------------------------------

def test_fast_preset_is_gpu_with_the_pieces_on_and_defaults_off():
    fast = PRESETS["fast"][1]
    assert PRESETS["fast"][0].startswith("gpu, the fast from-scratch recipe")
    assert (fast.sac.critic_layer_norm, fast.loop.n_step, fast.sac.ema_decay) == (True, 3, 0.999)
    assert fast.sac.distributional and not GPU.sac.distributional
    assert fast.sac.batch_size > GPU.sac.batch_size
    assert fast.loop.updates_per_step > GPU.loop.updates_per_step
    assert (fast.env.hold_steps, GPU.env.hold_steps) == (20, 0)
    assert (fast.checkpoint_every, GPU.checkpoint_every) == (0, 10)  # only the one at the end
    assert (fast.env.weights.landing, GPU.env.weights.landing) == (1.0, 0.0)
    assert dataclasses.replace(fast.env.weights, landing=0.0) == GPU.env.weights
    assert (dataclasses.replace(fast.env, hold_steps=0, weights=GPU.env.weights), fast.eval_tasks,
            fast.loop.num_envs) == (GPU.env, GPU.eval_tasks, GPU.loop.num_envs)
    assert from_json(TrainConfig, to_json(fast)) == fast
    default = SACConfig()
    assert (default.critic_layer_norm, default.ema_decay, LoopConfig().n_step) == (False, 0.0, 1)
    for bad in (dict(ema_decay=1.0), dict(ema_decay=-0.1)):
        with pytest.raises(ValueError, match="ema_decay"):
            SACConfig(**bad)
    with pytest.raises(ValueError, match="n_step"):
        dataclasses.replace(LoopConfig(), n_step=0)
    with pytest.raises(ValueError, match="prefill_steps"):
        LoopConfig(n_step=3, prefill_steps=1)


def test_fast_walk_is_the_fast_recipe_on_the_cpu_walkers_last_walking_env():
    """Against the shipped CPU walker's config.json: the same walking env (episode length and
    every reward weight); the fast preset's learner, with a scalar critic, and loop."""
    from pathlib import Path

    from locust_mjx.env.config import EnvConfig

    fast, walk = PRESETS["fast"][1], PRESETS["fast-walk"][1]
    saved = json.loads((Path(__file__).resolve().parents[1] / "results" / "cpu_walk_109m"
                        / "config.json").read_text())
    cpu_env = from_json(EnvConfig, saved["env"])
    assert dataclasses.replace(walk.env, impl=cpu_env.impl) == cpu_env
    assert walk.sac == dataclasses.replace(fast.sac, distributional=False)
    assert (walk.loop, walk.time_limit_min) == (fast.loop, fast.time_limit_min)
    assert {t.kind for t in walk.eval_tasks} == {"flat"}
