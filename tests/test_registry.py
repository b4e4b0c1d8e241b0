"""The learner registry: every --algo name is an entry, and a new learner is one module plus one
``register`` line. The toy learner below is such a module: a SAC variant that explores with its
greedy action, trained for one smoke epoch by train.py's machinery (make_run)."""

import dataclasses
import json

import jax
import pytest

from locust_mjx.learn.agents.sac import SAC
from locust_mjx.learn.learners import REGISTRY, Learner, learner, loops, names, register
from locust_mjx.run.config import SMOKE, TrainConfig


class GreedySAC(SAC):
    """SAC that collects its experience with the deterministic action."""

    def act(self, state, obs, key, deterministic: bool = False):
        return super().act(state, obs, None, deterministic=True)


TOY = Learner(name="toy-greedy-sac", settings="sac", make_agent=GreedySAC,
              make_trainer=loops.off_policy_trainer,
              env_steps_per_epoch=loops.off_policy_env_steps,
              grad_steps_per_epoch=loops.off_policy_grad_steps, sweep=False)


@pytest.fixture
def toy():
    register(TOY)
    yield TOY
    del REGISTRY[TOY.name]


def test_every_algo_is_an_entry_with_its_settings():
    assert names() == ("sac", "jca-star", "ddpg", "a2c", "ppo")
    for name in names():
        entry = learner(name)
        assert dataclasses.is_dataclass(getattr(TrainConfig(), entry.settings))
    assert names(host_env=True) == ("sac", "jca-star", "ddpg")
    assert [n for n in names() if learner(n).snapshot] == ["sac", "jca-star", "ddpg"]
    assert not TrainConfig(algo="jca-star").env.sim
    with pytest.raises(ValueError, match="unknown algo 'nope': choose from sac, jca-star"):
        learner("nope")
    with pytest.raises(ValueError, match="registered already"):
        register(learner("sac"))


def test_epoch_sizes_are_each_learners_own():
    cfg = SMOKE
    assert dataclasses.replace(cfg, algo="sac").env_steps_per_epoch() == 8 * 50
    assert dataclasses.replace(cfg, algo="a2c").env_steps_per_epoch() == 8 * 16 * 4
    # brax's PPO logs at num_evals points: ceil(4000 / (4 * 8 * 4 * 8)) updates of 8*4*8 steps
    ppo = dataclasses.replace(cfg, algo="ppo")
    assert ppo.env_steps_per_epoch() == 4 * 256
    assert ppo.grad_steps_per_epoch() == 4 * 4 * 2


@pytest.mark.timeout(900)
def test_a_toy_learner_registers_and_trains_one_smoke_epoch(toy, tmp_path):
    from locust_mjx.run.algos import make_run

    steps = SMOKE.loop.num_envs * (SMOKE.loop.prefill_steps + SMOKE.loop.steps_per_epoch)
    cfg = dataclasses.replace(SMOKE, algo=toy.name, run_dir=tmp_path / "toy",
                              total_env_steps=steps, progress=False)
    run = make_run(cfg, "smoke")
    assert isinstance(run.agent, GreedySAC)
    run_dir = run.train()
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1] and rows[-1]["env_steps"] == steps
    assert json.loads((run_dir / "config.json").read_text())["algo"] == toy.name
    assert (run_dir / "policy" / "policy.msgpack").is_file()
    assert not (run_dir / "agent").exists()  # no snapshot family: no learner snapshot
    with pytest.raises(ValueError, match="has no learner snapshot"):
        dataclasses.replace(cfg, warm_start=run_dir)
    assert jax.tree.leaves(run.agent.init(jax.random.PRNGKey(0)).params.actor)


@pytest.mark.parametrize("algo", ["sac", "ddpg"])
def test_a_data_parallel_size_error_names_the_learners_own_option(algo):
    """Checked before any device is used: three stand-in devices, a batch of 64."""
    from locust_mjx.env.probes import PointMass
    from locust_mjx.learn.networks import NetworkConfig

    env, entry = PointMass(), learner(algo)
    cfg = dataclasses.replace(SMOKE, algo=algo, loop=dataclasses.replace(
        SMOKE.loop, num_envs=6, replay_capacity=600))
    net = NetworkConfig(env.observation_size, env.action_size, (8,), (8,))
    agent = entry.make_agent(net, getattr(cfg, entry.settings))
    with pytest.raises(ValueError, match=rf"^{algo}\.batch_size = 64 is not divisible by the 3"):
        entry.make_trainer(env, 10, agent, cfg, [jax.devices()[0]] * 3)
