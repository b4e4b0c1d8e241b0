"""--sweep: the variants it describes, the errors it names, that a variant of the joint epoch
trains exactly as alone, and a sweep's run directories and resume."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env.probes import Bandit
from locust_mjx.learn.agents.sac import SAC, SACConfig
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.training import LoopConfig, Trainer
from locust_mjx.run.config import SMOKE
from locust_mjx.run.sweep import (
    TABLE_NAME,
    Sweep,
    apply,
    check_vmap,
    joint_epoch,
    parse_items,
    seed_groups,
    split_values,
)

ROOT = Path(__file__).resolve().parents[1]


def test_items_make_every_combination_and_files_list_variants(tmp_path):
    assert split_values("1e-3,[64,64],word") == ["1e-3", "[64,64]", "word"]
    grid = parse_items(("seed=0,1", "sac.actor-lr=1e-3,3e-4"))
    assert grid == [{"seed": 0, "sac.actor-lr": 1e-3}, {"seed": 0, "sac.actor-lr": 3e-4},
                    {"seed": 1, "sac.actor-lr": 1e-3}, {"seed": 1, "sac.actor-lr": 3e-4}]
    listed = tmp_path / "v.json"
    listed.write_text(json.dumps([{"loop.n_step": 3}, {"actor_hidden": [64, 64]}]))
    assert parse_items(("seed=4", str(listed))) == [{"seed": 4, "loop.n_step": 3},
                                                    {"seed": 4, "actor_hidden": [64, 64]}]
    cfg = apply(SMOKE, {"sac.actor-lr": 3e-4, "actor_hidden": [64, 64], "env.hold-steps": 5})
    assert cfg.sac.actor_lr == 3e-4 and cfg.actor_hidden == (64, 64) and cfg.env.hold_steps == 5
    assert cfg.critic_hidden == SMOKE.critic_hidden


@pytest.mark.parametrize("overrides, message", [
    ({"sac.actor_rate": 1e-3}, "sac.actor_rate: no such setting"),
    ({"seed.x": 1}, "seed.x: no such setting"),
    ({"time_limit_min": 5.0}, "share it"),
    ({"sac.actor_lr": "fast"}, 'expected a value like'),
    ({"loop.num_envs": 2.5}, "expected a value like"),
    ({"env.sim": 1}, "expected a value like"),
    ({"sac.batch_size": None}, "expected a value like"),  # not optional: null is refused
])
def test_bad_settings_are_named(overrides, message):
    with pytest.raises(ValueError, match=message):
        apply(SMOKE, overrides)


def test_an_optional_setting_takes_null():
    """``env.max_contacts=null,24`` compares MJX solving every contact with the cap."""
    variants = parse_items(("env.max_contacts=null,24",))
    assert [apply(SMOKE, v).env.max_contacts for v in variants] == [None, 24]


def test_train_py_names_a_bad_sweep_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "train.py", "smoke", "--run-dir", str(tmp_path / "s"),
                           "--sweep", "sac.actor_rate=1,2"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "train.py: --sweep sac.actor_rate: no such setting (see python train.py --help)"]
    assert not (tmp_path / "s").exists()  # nothing written before every variant is checked


def test_a_trainer_in_a_joint_epoch_trains_as_it_would_alone():
    # the second differs in its shapes (batch, n-step window, width), not only its key
    env = Bandit()
    trainers = [Trainer(env, 1, SAC(NetworkConfig(1, 1, hidden, hidden), SACConfig(batch_size=b)),
                        LoopConfig(num_envs=4, steps_per_epoch=5, prefill_steps=4,
                                   replay_capacity=256, n_step=n))
                for hidden, b, n in (((8,), 16, 1), ((16,), 8, 2))]
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    starts = [t.prefill(t.init(k)) for t, k in zip(trainers, keys, strict=True)]
    joint = joint_epoch(trainers)(tuple(jax.tree.map(jnp.copy, c) for c in starts))
    for t, start, (carry, metrics) in zip(trainers, starts, joint, strict=True):
        alone, alone_metrics = t.epoch(start)
        for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(carry), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert jax.tree.map(float, alone_metrics) == jax.tree.map(float, metrics)


def tiny(epochs: int, **kw):
    steps = SMOKE.loop.num_envs * (SMOKE.loop.prefill_steps + epochs * SMOKE.loop.steps_per_epoch)
    return dataclasses.replace(SMOKE, total_env_steps=steps, checkpoint_every=1, progress=False,
                               **kw)


def rows(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.timeout(900)
def test_a_sweep_writes_a_run_per_variant_and_resumes_them_all(tmp_path):
    sweep = Sweep(tiny(1, run_dir=tmp_path / "sweep", sweep=("seed=0,1",)))
    root = sweep.train()
    names = sorted(p.name for p in root.iterdir() if p.is_dir())
    assert names == ["00-seed=0", "01-seed=1"]
    assert json.loads((root / "sweep.json").read_text())["variants"] == {
        "00-seed=0": {"seed": 0}, "01-seed=1": {"seed": 1}}
    for name, seed in zip(names, (0, 1), strict=True):
        saved = json.loads((root / name / "config.json").read_text())
        assert saved["seed"] == seed and saved["sweep"] == [] and len(rows(root / name)) == 1
    assert (root / names[0] / "policy/policy.msgpack").read_bytes() != (
        root / names[1] / "policy/policy.msgpack").read_bytes()
    with pytest.raises(FileExistsError, match="--resume"):
        Sweep(tiny(1, run_dir=root, sweep=("seed=0,1",)))
    # resumed with a larger budget, every variant trains on from its checkpoint (here with the
    # seeds vmapped: the real env, replay and learner batched along a new axis)
    Sweep(tiny(2, resume=root, sweep_vmap=True)).train()
    for name in names:
        assert [r["epoch"] for r in rows(root / name)] == [1, 2]
    table = (root / TABLE_NAME).read_text()
    assert all(f"| {n} | {SMOKE.loop.num_envs * 150} |" in table for n in names)


def test_seed_variants_run_vmapped_as_they_would_alone():
    # two seeds of one config in one vmapped computation, beside a third config on its own
    env = Bandit()

    def make(hidden):
        return Trainer(env, 1, SAC(NetworkConfig(1, 1, hidden, hidden), SACConfig(batch_size=16)),
                       LoopConfig(num_envs=4, steps_per_epoch=5, prefill_steps=4,
                                  replay_capacity=256, n_step=2))
    trainers = [make((8,)), make((16,)), make((8,))]
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    starts = [t.prefill(t.init(k)) for t, k in zip(trainers, keys, strict=True)]
    joint = joint_epoch(trainers, [[0, 2], [1]])(tuple(jax.tree.map(jnp.copy, c) for c in starts))
    for t, start, (carry, metrics) in zip(trainers, starts, joint, strict=True):
        alone, alone_metrics = t.epoch(start)
        for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(carry), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
        for k, v in alone_metrics.items():
            np.testing.assert_allclose(float(metrics[k]), float(v), rtol=1e-4, atol=1e-5, err_msg=k)
    # the two seeds trained apart: their actors differ
    assert not np.allclose(np.asarray(jax.tree.leaves(joint[0][0])[0]),
                           np.asarray(jax.tree.leaves(joint[2][0])[0]))


def test_seed_groups_leave_out_only_the_seed_and_where_a_run_writes(tmp_path):
    base = dataclasses.replace(SMOKE, progress=False)
    cfgs = [dataclasses.replace(base, seed=0, run_dir=tmp_path / "a"),
            dataclasses.replace(base, seed=1, run_dir=tmp_path / "b"),
            dataclasses.replace(base, seed=0, loop=dataclasses.replace(base.loop, n_step=2)),
            dataclasses.replace(base, seed=2, resume=tmp_path / "a")]
    assert seed_groups(cfgs) == [[0, 1, 3], [2]]
    with pytest.raises(ValueError, match="--sweep seed=0,1"):
        check_vmap(dataclasses.replace(base, sweep_vmap=True))
    check_vmap(dataclasses.replace(base, sweep_vmap=True, sweep=("seed=0,1",)))
