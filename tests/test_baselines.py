"""Baselines (issue 7): DDPG, A2C and brax's PPO learn probes with known answers; train.py runs
every algorithm; the comparison command writes its summary and plot."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env.probes import Bandit, PointMass
from locust_mjx.learn.agents.a2c import A2C, A2CConfig, Rollout, gae
from locust_mjx.learn.agents.ddpg import DDPG, DDPGConfig
from locust_mjx.learn.agents.ppo import PPOConfig, PPOPolicy, check_num_envs
from locust_mjx.learn.agents.ppo import train as train_ppo
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.onpolicy import OnPolicyConfig, OnPolicyTrainer
from locust_mjx.learn.policy import Policy
from locust_mjx.learn.replay import Transition
from locust_mjx.learn.training import LoopConfig, Trainer

ROOT = Path(__file__).resolve().parents[1]
# the baselines' own code paths; sac runs end to end in test_train.py (CI's smoke run) and
# jca-star is sac on an env with sim=False (a config, checked below; the reward terms it drops
# are tested in test_rewards.py). Each algo here is one more compiled MJX epoch (minutes on CI).
ALGOS = ("ddpg", "a2c", "ppo")
# a few epochs of 20-step episodes: enough to run every code path, small enough for CI's CPU
TINY = ["--total-env-steps", "800", "--env.episode-seconds", "0.2", "--loop.prefill-steps", "10",
        "--loop.steps-per-epoch", "20", "--onpolicy.rollouts-per-epoch", "2", "--ppo.num-evals", "2"]


def small_batch():
    rng = np.random.default_rng(0)
    return Transition(obs=jnp.asarray(rng.normal(size=(4, 3)), jnp.float32),
                      action=jnp.asarray(rng.uniform(-1, 1, (4, 2)), jnp.float32),
                      reward=jnp.array([1.0, -0.5, 0.25, 2.0]),
                      next_obs=jnp.asarray(rng.normal(size=(4, 3)), jnp.float32),
                      terminated=jnp.array([0.0, 1.0, 0.0, 0.0]),
                      truncated=jnp.array([0.0, 0.0, 1.0, 0.0]))


def test_ddpg_losses_by_hand():
    ddpg = DDPG(NetworkConfig(3, 2, (8,), (8,)), DDPGConfig(batch_size=4, discount=0.9,
                                                            reward_scale=2.0))
    p = ddpg.init(jax.random.PRNGKey(0)).params
    b = small_batch()
    next_a = np.tanh(np.asarray(ddpg.actor.apply(p.actor_target, b.next_obs)[0]))
    q_next = np.asarray(ddpg.q.apply(p.q_target, b.next_obs, next_a))
    target = 2.0 * np.asarray(b.reward) + 0.9 * np.array([1.0, 0.0, 1.0, 1.0]) * q_next
    q = np.asarray(ddpg.q.apply(p.q, b.obs, b.action))
    assert float(ddpg.q_loss(p.q, p, b)) == pytest.approx(0.5 * np.mean((q - target) ** 2), rel=1e-5)
    a = np.tanh(np.asarray(ddpg.actor.apply(p.actor, b.obs)[0]))
    assert float(ddpg.actor_loss(p.actor, p, b)) == pytest.approx(
        -np.mean(np.asarray(ddpg.q.apply(p.q, b.obs, a))), rel=1e-5)


def test_ddpg_config_names_bad_values():
    with pytest.raises(ValueError, match="exploration_noise = -0.1"):
        DDPGConfig(exploration_noise=-0.1)
    with pytest.raises(ValueError, match="tau = 0.0"):
        DDPGConfig(tau=0.0)
    with pytest.raises(ValueError, match="gae_lambda = 1.5"):
        A2CConfig(gae_lambda=1.5)
    with pytest.raises(ValueError, match="loop.num_envs = 3"):
        check_num_envs(PPOConfig(batch_size=4, num_minibatches=1), 3)


def test_gae_by_hand():
    """Termination stops bootstrapping, truncation bootstraps from the true last observation,
    and both cut the recursion (the next row is a new episode)."""
    a2c = A2C(NetworkConfig(1, 1, (4,), (4,)), A2CConfig(discount=0.5, gae_lambda=0.5))
    v_params = a2c.init(jax.random.PRNGKey(0)).params.v
    obs = jnp.arange(4.0).reshape(4, 1, 1)
    nxt = obs + 10.0
    ro = Rollout(obs=obs, pre_action=jnp.zeros((4, 1, 1)), reward=jnp.ones((4, 1)), next_obs=nxt,
                 terminated=jnp.array([[0.0], [1.0], [0.0], [0.0]]),
                 done=jnp.array([[0.0], [1.0], [1.0], [0.0]]))  # row 2: a truncation
    adv, _ = a2c.advantages(v_params, ro)
    v = np.asarray(a2c.v.apply(v_params, obs))[:, 0]
    vn = np.asarray(a2c.v.apply(v_params, nxt))[:, 0]
    delta = 1.0 + 0.5 * np.array([1, 0, 1, 1]) * vn - v
    expected = [delta[0] + 0.25 * delta[1], delta[1], delta[2], delta[3]]
    np.testing.assert_allclose(np.asarray(adv)[:, 0], expected, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(gae(jnp.ones((3, 1)), 0.5, jnp.zeros((3, 1))))[:, 0],
                               [1.75, 1.5, 1.0])


@pytest.mark.timeout(600)
def test_ddpg_finds_the_bandit_optimum():
    env = Bandit(optimum=0.5)
    ddpg = DDPG(NetworkConfig(1, 1, (32, 32), (32, 32)),
                DDPGConfig(batch_size=64, actor_lr=1e-3, critic_lr=1e-3, exploration_noise=0.2))
    trainer = Trainer(env, 1, ddpg, LoopConfig(num_envs=16, steps_per_epoch=20, prefill_steps=10,
                                               replay_capacity=4096))
    carry = trainer.prefill(trainer.init(jax.random.PRNGKey(0)))
    for _ in range(20):
        carry, metrics = trainer.epoch(carry)
    obs = jnp.ones((1, 1))
    assert float(ddpg.act(carry.agent, obs, None, deterministic=True)[0, 0]) == pytest.approx(0.5, abs=0.1)
    q = float(ddpg.q.apply(carry.agent.params.q, carry.agent.normalizer(obs), jnp.array([[0.5]]))[0])
    assert q == pytest.approx(0.0, abs=0.05)  # Q(s, a*) = r(a*) = 0: the episode ends
    assert np.isfinite(float(metrics["loss/q"]))


@pytest.mark.timeout(600)
def test_a2c_drives_the_point_mass_to_its_goal():
    """20-step episodes end in a truncation: the returns must bootstrap there to learn."""
    env = PointMass()
    a2c = A2C(NetworkConfig(2, 1, (32, 32), (32, 32)),
              A2CConfig(discount=0.9, actor_lr=1e-3, critic_lr=3e-3, entropy_cost=0.0))
    trainer = OnPolicyTrainer(env, 20, a2c, OnPolicyConfig(unroll_length=10, rollouts_per_epoch=20),
                              num_envs=32)
    carry = trainer.init(jax.random.PRNGKey(0))
    first = None
    for _ in range(15):
        carry, metrics = trainer.epoch(carry)
        first = first if first is not None else float(metrics["episode/return"])
    assert int(carry.env_steps) == 15 * 32 * 10 * 20
    for x0 in np.linspace(-1.0, 1.0, 9):
        s = env.reset(jax.random.PRNGKey(0)).replace(data=jnp.float32(x0), obs=env._obs(x0))
        for _ in range(20):
            s = env.step(s, a2c.act(carry.agent, s.obs[None], None, deterministic=True)[0])
        assert float(s.metrics["distance"]) < 0.05, x0
    assert float(metrics["episode/return"]) > first


@pytest.mark.timeout(600)
def test_brax_ppo_finds_the_bandit_optimum():
    """At learning rate 3e-3 the mean action reached 0.5 after one update and then wandered
    (to 0.34-0.83 by the fourth, by seed and XLA's float rounding): PPO's normalised advantages
    amplify noise once every reward is near the best. At 1e-3, for twice as long, seeds 0-3 all
    ended within 0.015 of it."""
    net = NetworkConfig(1, 1, (16, 16), (16, 16))
    policy, actions = PPOPolicy(net), []
    cfg = PPOConfig(unroll_length=1, batch_size=16, num_minibatches=4, num_evals=4,
                    learning_rate=1e-3, discounting=0.9)
    final = train_ppo(Bandit(0.5), cfg, net, 1, 8 * cfg.env_steps_per_update() * 16, 0,
                      lambda step, state: actions.append(
                          float(policy.act(state, jnp.ones((1, 1)), None, deterministic=True)[0, 0])),
                      num_envs=16)
    assert len(actions) == 5  # the initial policy and one per evaluation point
    assert abs(actions[-1] - 0.5) < 0.05 < 0.1 < abs(actions[0] - 0.5)
    assert float(policy.act(final, jnp.ones((1, 1)), None, deterministic=True)[0, 0]) == \
        pytest.approx(actions[-1])


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """The comparison command at a tiny size: every baseline, one seed each (each is a fresh MJX
    compile, minutes on CI's CPU; the averaging over seeds is checked by hand below), under a
    wall-clock budget that the runs' 800 env steps end well inside: DDPG and A2C train as sweeps
    of their seeds, PPO one seed after another (test_compare_budget.py has the budget's
    arithmetic)."""
    out = tmp_path_factory.mktemp("algos") / "cmp"
    cmd = [sys.executable, "-m", "locust_mjx.run.compare", "--preset", "smoke", "--algos", *ALGOS,
           "--seeds", "1", "--budget-min", "60", "--out", str(out), "--", *TINY]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, cmd


def test_summary_averages_seeds_by_hand(tmp_path):
    """Two seeds whose evaluations fall at different env steps: each grid point averages the
    seeds whose curve covers it (interpolated), and no seed is extrapolated."""
    from locust_mjx.run.compare import summarize_algo

    runs = {"a": [(0, 10.0, 5.0, 1.0), (100, 20.0, 3.0, 2.0), (200, 30.0, 1.0, 3.0)],
            "b": [(0, 0.0, 9.0, 1.5), (100, 40.0, 5.0, 2.5)]}  # seed b stops at 100 steps
    for name, rows in runs.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.jsonl").write_text("".join(
            json.dumps({"env_steps": e, "eval/return": r, "eval/landing_error_cm": c,
                        "wall_s": w}) + "\n" for e, r, c, w in rows)
            + json.dumps({"env_steps": 250, "wall_s": 9.0}) + "\n")  # a row with no evaluation
    s = summarize_algo([tmp_path / "a", tmp_path / "b"])
    steps = s["vs_env_steps"]
    assert steps["env_steps"] == [0.0, 100.0, 200.0]
    assert steps["return"]["mean"] == pytest.approx([5.0, 30.0, 30.0])
    assert steps["return"]["std"] == pytest.approx([5.0, 10.0, 0.0])
    assert steps["landing_error_cm"]["n"] == [2, 2, 1]
    wall = s["vs_wall_s"]  # 25 points from 1.0 s to 3.0 s; seed b covers 1.5-2.5 s
    assert wall["wall_s"][0] == 1.0 and wall["wall_s"][-1] == 3.0
    assert wall["return"]["n"][0] == 1 and wall["return"]["n"][12] == 2  # 2.0 s
    assert wall["return"]["mean"][12] == pytest.approx((20.0 + 20.0) / 2)  # b: halfway 0 -> 40
    assert s["final"]["return_mean"] == pytest.approx(35.0)
    assert s["final"]["landing_error_cm_std"] == pytest.approx(2.0)
    assert s["final"]["seeds"] == 2 and s["final"]["env_steps"] == pytest.approx(150.0)


def test_train_py_parses_every_algo():
    import tyro

    from locust_mjx.run.config import PRESETS

    for algo in ("sac", "jca-star", *ALGOS):
        cfg = tyro.extras.overridable_config_cli(PRESETS, args=["smoke", "--algo", algo])
        assert cfg.algo == algo
        assert cfg.env.sim is (algo != "jca-star")  # JCA*: the same SAC without the SIM


@pytest.mark.timeout(1500)
@pytest.mark.parametrize("algo", ALGOS)
def test_every_algo_trains_end_to_end(compared, algo):
    (run_dir,) = map(Path, json.loads((compared[0] / "summary.json").read_text())["algos"][algo]["runs"])
    assert run_dir == compared[0] / algo / ("seed0" if algo == "ppo" else "00-seed=0")
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["algo"] == algo
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["env_steps"] >= 800 and all("wall_s" in r for r in rows)
    assert np.isfinite(rows[-1]["eval/landing_error_cm"])
    if algo != "ppo":  # brax's loop reports no training episodes, and keeps no checkpoints
        assert any((run_dir / "checkpoints").iterdir())
        assert any(np.isfinite(r.get("episode/return", np.nan)) for r in rows)
    action = Policy(run_dir)(np.zeros((2, 62), np.float32))
    assert action.shape == (2, 9) and np.all(np.abs(action) <= 1)


@pytest.mark.timeout(1500)
def test_compare_writes_summary_and_plot(compared):
    out, cmd = compared
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["algos"]) == set(ALGOS)
    for s in summary["algos"].values():
        assert s["final"]["seeds"] == 1 and len(s["runs"]) == 1
        for axis in ("env_steps", "wall_s"):
            curve = s[f"vs_{axis}"]
            assert len(curve[axis]) == len(curve["return"]["mean"]) == len(curve["return"]["std"])
            assert set(curve["landing_error_cm"]["n"]) == {1}
    assert (out / "comparison.png").stat().st_size > 10_000 and (out / "table.md").is_file()
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode != 0 and "--overwrite" in again.stderr
    before = {p: p.read_bytes() for p in out.rglob("metrics.jsonl")}
    resumed = subprocess.run([*cmd[:cmd.index("--")], "--resume", *cmd[cmd.index("--"):]],
                             cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert resumed.stdout.count("finished, kept") == len(ALGOS)  # nothing trains again
    assert {p: p.read_bytes() for p in out.rglob("metrics.jsonl")} == before
    assert json.loads((out / "summary.json").read_text()) == summary


def test_every_learner_steps_loop_num_envs():
    """One home for the envs count; config.json of runs from when the on-policy loop and PPO
    had their own read it as loop.num_envs, for their learner."""
    from locust_mjx.run.config import TrainConfig, saved_config, to_json

    assert not hasattr(OnPolicyConfig(), "num_envs") and not hasattr(PPOConfig(), "num_envs")
    for algo, field in (("a2c", "onpolicy"), ("ppo", "ppo"), ("sac", "onpolicy")):
        data = to_json(TrainConfig(algo=algo))
        data[field]["num_envs"] = 32
        assert saved_config(data).loop.num_envs == (8 if algo == "sac" else 32), algo


@pytest.mark.parametrize("make, field, value", [
    ("sac", "discount", 1.5), ("sac", "max_grad_norm", 0.0), ("ddpg", "tau", 0.0),
    ("ddpg", "exploration_noise", -0.1), ("a2c", "gae_lambda", 1.1), ("a2c", "entropy_cost", -1.0)])
def test_agent_configs_name_the_bad_field(make, field, value):
    from locust_mjx.learn.agents.a2c import A2CConfig
    from locust_mjx.learn.agents.ddpg import DDPGConfig
    from locust_mjx.learn.agents.sac import SACConfig

    cls = {"sac": SACConfig, "ddpg": DDPGConfig, "a2c": A2CConfig}[make]
    with pytest.raises(ValueError, match=rf"{cls.__name__}\.{field} = {value}"):
        cls(**{field: value})
    cls()  # the defaults pass
