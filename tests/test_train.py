"""train.py end to end, exact resume from a checkpoint, and the run directory's safety rules."""

import dataclasses
import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.learn.policy import Policy, PolicyError
from locust_mjx.run.checkpoint import Checkpointer
from locust_mjx.run.config import SMOKE, TrainConfig, from_json, to_json
from locust_mjx.run.layout import prepare_run_dir
from locust_mjx.run.ranking import BEST_KEYS, eval_score, read_top
from locust_mjx.run.run import Run


def tiny(run_dir, epochs, **kw):
    """The smoke preset cut to ``epochs`` epochs. Its epochs keep the smoke run's length, so
    that these runs load the smoke run's compiled programs from the persistent cache."""
    steps = SMOKE.loop.num_envs * (SMOKE.loop.prefill_steps + epochs * SMOKE.loop.steps_per_epoch)
    return dataclasses.replace(SMOKE, run_dir=run_dir, total_env_steps=steps,
                               checkpoint_every=1, progress=False, **kw)


@pytest.mark.timeout(900)
def test_smoke_preset_end_to_end(smoke_run):
    for name in ("config.json", "metrics.jsonl", "policy/policy.json", "policy/policy.msgpack"):
        assert (smoke_run / name).is_file(), name
    assert any((smoke_run / "checkpoints").iterdir())
    assert any((smoke_run / "tb").iterdir())
    rows = [json.loads(line) for line in (smoke_run / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["env_steps"] >= SMOKE.total_env_steps and "eval/landing_error_cm" in rows[-1]
    # one eval task of one seed: its mean is the worst task's, and it is nowhere near the target
    assert rows[-1]["eval/worst_task_error_cm"] == pytest.approx(rows[-1]["eval/landing_error_cm"])
    assert rows[-1]["eval/tasks_at_target"] == 0
    saved = from_json(TrainConfig, json.loads((smoke_run / "config.json").read_text()))
    assert saved.loop == SMOKE.loop and saved.env == SMOKE.env
    policy = Policy(smoke_run)  # a run directory loads its exported policy
    action = policy(np.zeros((3, 62), np.float32))
    assert action.shape == (3, 9) and np.all(np.abs(action) <= 1)
    # the one evaluation is the best so far: policy-best is that same policy, and says so
    best = json.loads((smoke_run / "policy-best" / "policy.json").read_text())["selected"]
    assert best == {k: rows[-1][k] for k in BEST_KEYS}
    assert ((smoke_run / "policy-best" / "policy.msgpack").read_bytes()
            == (smoke_run / "policy" / "policy.msgpack").read_bytes())


@pytest.mark.timeout(900)
def test_resume_continues_exactly(tmp_path):
    straight = Run(tiny(tmp_path / "a", 3, snapshot_every_s=1e-3))
    straight.train()
    # a policy every snapshot_every_s of wall clock: here after every epoch, named by wall
    # seconds and env steps, each loadable
    timed = sorted((tmp_path / "a" / "policy-time").iterdir())
    rows_a = [json.loads(line) for line in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    assert [int(d.name.split("-")[1]) for d in timed] == [r["env_steps"] for r in rows_a]
    assert all(Policy(d).net.obs_size == 62 for d in timed)
    resumed = Run(tiny(tmp_path / "b", 2, keep_top=2))
    resumed.train()
    # as if killed after logging epoch 3 but before its checkpoint: that row is set aside
    log = tmp_path / "b" / "metrics.jsonl"
    killed = {"epoch": 3, "env_steps": 0, "wall_s": 1e6}
    log.write_text(log.read_text() + json.dumps(killed) + "\n")
    again = Run(dataclasses.replace(tiny(None, 3), resume=tmp_path / "b"))
    again.train()
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2, 3]
    assert rows[2]["wall_s"] > rows[1]["wall_s"] > rows[0]["wall_s"]  # wall-clock keeps counting
    assert rows[2]["wall_s"] < 1e6
    orphans = tmp_path / "b" / "metrics.orphaned-2.jsonl"
    assert json.loads(orphans.read_text()) == killed
    # policy-best is the best evaluation of the log, across the resume
    evals = [r for r in rows if "eval/worst_task_error_cm" in r]
    assert [r["epoch"] for r in evals] == [2, 3]
    best_json = tmp_path / "b" / "policy-best" / "policy.json"
    assert json.loads(best_json.read_text())["selected"]["epoch"] == max(evals, key=eval_score)["epoch"]
    check_policy_top_keeps_the_best_evaluations(again, evals)
    check_policy_best_is_kept_only_for_a_better_evaluation(again, best_json)
    like = straight.trainer.init(jax.random.PRNGKey(0))
    a = Checkpointer(tmp_path / "a" / "checkpoints").restore(like)
    b_checkpoints = Checkpointer(tmp_path / "b" / "checkpoints")
    assert b_checkpoints.latest_step() == 3
    b = b_checkpoints.restore(like)
    for x, y in zip(jax.tree.leaves(a.agent), jax.tree.leaves(b.agent), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(np.asarray(a.buffer.data.obs), np.asarray(b.buffer.data.obs))


def check_policy_top_keeps_the_best_evaluations(run: Run, evals: list[dict]):
    top = run.run_dir / "policy-top"

    def kept():
        assert run.kept.top == read_top(run.run_dir)  # what the run holds is what is on disk
        return sorted(p.name for p in top.iterdir())

    # keep_top 2: both evaluations, one from before the resume (read back from disk)
    assert kept() == [f"{r['env_steps']:012d}" for r in evals]
    carry = run.trainer.init(jax.random.PRNGKey(0))
    fake = {k: 0.0 for k in BEST_KEYS}

    def offer(steps: int, worst_cm: float, **more) -> list[str]:
        """An evaluation of 12 tasks at the target, ``10**9 + steps`` env steps in."""
        run.kept.keep_if_top(carry, {**fake, "env_steps": 10**9 + steps, "eval/tasks_at_target": 12.0,
                                "eval/worst_task_error_cm": worst_cm, **more})
        return kept()

    def names(*steps: int) -> list[str]:
        return [f"{10**9 + k:012d}" for k in steps]

    real = [f"{r['env_steps']:012d}" for r in evals]
    assert offer(0, 1e9, **{"eval/tasks_at_target": 0.0}) == real  # worse: not kept
    assert offer(1, 0.0, **{"eval/nonfinite": 1.0}) == real  # diverged: not kept
    better = max(evals, key=eval_score)  # the better of the two stays
    assert offer(2, 0.5) == sorted([f"{better['env_steps']:012d}", *names(2)])
    assert offer(3, 0.4) == names(2, 3)
    assert offer(4, 0.5) == names(2, 3)  # a tie with the worst kept one leaves the earlier one
    assert offer(5, 0.4) == names(3, 5)  # a better one pushes out the worst
    assert offer(6, 0.3) == names(3, 6)  # of two equal worst ones, the later goes
    # a half-written export left by a killed run is not one of the kept policies
    (third, sixth), (seventh,) = names(3, 6), names(7)
    shutil.copytree(top / sixth, top / f"{seventh}.tmp")
    assert set(read_top(run.run_dir)) == {third, sixth}
    selected = json.loads((top / sixth / "policy.json").read_text())["selected"]
    assert selected["eval/worst_task_error_cm"] == 0.3
    assert Policy(top / sixth)(np.zeros((1, 62), np.float32)).shape == (1, 9)
    (top / third / "policy.json").write_text("{")
    with pytest.raises(ValueError, match=f"{third}/policy.json is corrupt"):
        read_top(run.run_dir)
    shutil.rmtree(top)


def check_policy_best_is_kept_only_for_a_better_evaluation(run: Run, best_json: Path):
    carry = run.trainer.init(jax.random.PRNGKey(0))
    before = best_json.read_text()
    fake = {k: 0.0 for k in BEST_KEYS}
    run.kept.keep_if_best(carry, {**fake, "epoch": 98, "eval/worst_task_error_cm": 1e9})  # worse
    # every task at target, but an episode diverged (its zeroed metrics look like a landing)
    run.kept.keep_if_best(carry, {**fake, "epoch": 97, "eval/tasks_at_target": 12.0,
                             "eval/nonfinite": 1.0})
    assert best_json.read_text() == before
    run.kept.keep_if_best(carry, {**fake, "epoch": 99, "eval/tasks_at_target": 12.0,
                             "eval/worst_task_error_cm": 0.5})
    assert json.loads(best_json.read_text())["selected"]["epoch"] == 99
    assert sorted(p.name for p in best_json.parents[1].glob("policy-best*")) == ["policy-best"]
    assert Policy(best_json.parent)(np.zeros((1, 62), np.float32)).shape == (1, 9)
    # a damaged policy-best/ stops a resume before it trains, and names the file
    best_json.write_text("{")
    with pytest.raises(ValueError, match="policy-best/policy.json is corrupt"):
        Run(dataclasses.replace(run.cfg, resume=run.run_dir)).train()


@pytest.mark.timeout(900)
def test_the_evaluation_compiled_beside_training_is_the_jitted_one_and_checkpoint_every_0(tmp_path):
    run = Run(dataclasses.replace(tiny(tmp_path / "r", 2), checkpoint_every=0, compile_ahead=True))
    run.train()
    # checkpoint_every 0: one checkpoint, at the end; the evaluation ran from the program
    # compiled in its own thread, and gives what the jitted function gives
    assert sorted(Checkpointer(tmp_path / "r" / "checkpoints").manager.all_steps()) == [2]
    assert run._evaluate_compiled.done() and run._epoch_compiled.done()
    # the programs compiled ahead train what the ones compiled at their first call train
    plain = Run(dataclasses.replace(tiny(tmp_path / "p", 2), checkpoint_every=0, compile_ahead=False))
    plain.train()
    assert plain._epoch_compiled is None
    assert ((tmp_path / "r" / "policy" / "policy.msgpack").read_bytes()
            == (tmp_path / "p" / "policy" / "policy.msgpack").read_bytes())
    carry = run.trainer.init(jax.random.PRNGKey(3))
    compiled = run.evaluate(carry)
    run._evaluate_compiled = None
    assert run.evaluate(carry) == compiled
    # off by default on a CPU backend, where the compiles would only compete for its cores
    assert not tiny(None, 1).compiles_ahead() and jax.default_backend() == "cpu"
    with pytest.raises(ValueError, match="checkpoint_every, eval_every"):
        dataclasses.replace(tiny(None, 1), checkpoint_every=-1)


def test_a_checkpoint_of_another_training_state_is_named(tmp_path):
    from locust_mjx.run.checkpoint import CheckpointError

    saved = Checkpointer(tmp_path / "c")
    saved.save(3, {"a": jnp.zeros(4), "b": jnp.ones((4, 3))})
    saved.close()
    with pytest.raises(CheckpointError, match=r"step 3 .* does not fit .* 2 saved arrays "
                       r"against 3 expected, the first difference at leaf 1 \(saved \(4, 3\), "
                       r"expected \(4,\)\).* --warm-start"):
        # a state with one more leaf, as after a new field of the task
        Checkpointer(tmp_path / "c").restore({"a": jnp.zeros(4), "a2": jnp.zeros(4),
                                              "b": jnp.ones((4, 3))})


def test_a_restored_state_lowers_as_the_fresh_one(tmp_path):
    """A resumed single-device run compiles the programs of the run that wrote the checkpoint
    (and so finds them in the compilation cache): its arrays are placed as fresh ones are."""
    fresh = {"a": jnp.arange(4.0), "b": jnp.ones((2, 3), jnp.int32)}
    saved = Checkpointer(tmp_path / "c")
    saved.save(1, jax.tree.map(lambda x: x + 1, fresh))
    saved.close()
    back = Checkpointer(tmp_path / "c").restore(fresh)
    np.testing.assert_array_equal(np.asarray(back["a"]), np.arange(4.0) + 1)
    assert back["b"].dtype == jnp.int32 and not any(x.committed for x in jax.tree.leaves(back))
    step = jax.jit(lambda s: jax.tree.map(lambda x: x * 2, s), donate_argnums=0)
    assert step.lower(back).as_text() == step.lower(fresh).as_text()


def test_existing_run_dir_is_not_overwritten(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="--overwrite"):
        prepare_run_dir(tiny(run_dir, 1), "smoke")
    assert (run_dir / "keep.txt").read_text() == "mine"
    with pytest.raises(FileNotFoundError, match="not a run dir"):
        prepare_run_dir(dataclasses.replace(tiny(None, 1), resume=tmp_path / "nothing"), "smoke")


def test_config_round_trips_through_json():
    cfg = tiny(Path("runs/x"), 2)
    assert from_json(TrainConfig, json.loads(json.dumps(to_json(cfg)))) == cfg
    with pytest.raises(ValueError, match="unknown field"):
        from_json(TrainConfig, {**to_json(cfg), "learning_rat": 1})


def test_bad_policy_directories_are_named(tmp_path, smoke_run):
    with pytest.raises(PolicyError, match="is missing"):
        Policy(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "policy.json").write_text((smoke_run / "policy" / "policy.json").read_text())
    (broken / "policy.msgpack").write_bytes(b"not msgpack")
    with pytest.raises(PolicyError, match="corrupt"):
        Policy(broken)
    with pytest.raises(PolicyError, match="size 5"):
        Policy(smoke_run)(np.zeros((1, 5)))


@pytest.mark.timeout(900)
def test_warm_start_continues_the_learner_with_a_new_replay(tmp_path):
    from locust_mjx.learn.networks import LOG_STD_MIN
    from locust_mjx.learn.snapshot import load_snapshot, read_meta, save_snapshot

    first = Run(tiny(tmp_path / "a", 2))
    first.train()
    rows_a = [json.loads(line) for line in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    meta = read_meta(tmp_path / "a", algo="sac", network=first.net.to_json())
    assert (meta["epoch"], meta["env_steps"]) == (2, rows_a[-1]["env_steps"])
    assert meta["wall_s"] == rows_a[-1]["wall_s"]
    # make the snapshot's policy unmistakable: every action tanh(0.5) = 0.46, nearly noiseless
    like = first.trainer.init(jax.random.PRNGKey(0)).agent
    state, _ = load_snapshot(tmp_path / "a", like, algo="sac", network=first.net.to_json())
    last = max(state.params.actor["params"]["MLP_0"])  # the output layer: mean, then log-std
    layer = state.params.actor["params"]["MLP_0"][last]
    layer["kernel"] = np.zeros_like(layer["kernel"])
    layer["bias"] = np.concatenate([np.full(9, 0.5), np.full(9, LOG_STD_MIN)]).astype(np.float32)
    save_snapshot(tmp_path / "a" / "agent", state, algo="sac", network=first.net.to_json(),
                  progress={k: meta[k] for k in ("epoch", "env_steps", "wall_s")})
    # jca-star trains the same SAC state (on an env without SIM), so it may continue it; with
    # epochs of another length, a budget of exactly one more such epoch (the budget is in env
    # steps, the snapshot's and the refill's included: counted in epochs it would run three)
    refill = SMOKE.loop.num_envs * SMOKE.loop.prefill_steps  # the new replay, from the policy
    epoch_len = 20
    one_epoch = SMOKE.loop.num_envs * epoch_len
    cfg = tiny(tmp_path / "w", 3)
    cfg = dataclasses.replace(cfg, warm_start=tmp_path / "a", algo="jca-star",
                              loop=dataclasses.replace(cfg.loop, steps_per_epoch=epoch_len),
                              total_env_steps=meta["env_steps"] + refill + one_epoch)
    warm = Run(cfg)
    warm.train()
    (row,) = [json.loads(line) for line in (tmp_path / "w" / "metrics.jsonl").read_text().splitlines()]
    assert row["epoch"] == 3 and row["env_steps"] == meta["env_steps"] + refill + one_epoch
    assert row["wall_s"] > meta["wall_s"]
    like = warm.trainer.init(jax.random.PRNGKey(0))
    done = Checkpointer(tmp_path / "w" / "checkpoints").restore(like)
    # the learner went on counting from the snapshot's 2 epochs of updates (a fresh one would
    # be at the one epoch's)
    per_step = int(first.cfg.loop.updates_per_step)
    assert int(done.agent.grad_steps) == per_step * (2 * SMOKE.loop.steps_per_epoch + epoch_len)
    assert int(done.buffer.size) == refill + one_epoch  # the replay started empty
    # and was refilled by the snapshot's policy, not by uniform actions
    np.testing.assert_allclose(np.asarray(done.buffer.data.action[:refill]), np.tanh(0.5), atol=0.05)


def test_warm_start_refuses_what_it_cannot_continue(tmp_path):
    from locust_mjx.learn.agents.sac import SAC
    from locust_mjx.learn.networks import NetworkConfig
    from locust_mjx.learn.snapshot import SnapshotError, load_snapshot, read_meta, save_snapshot
    from locust_mjx.run.run import check_warm_start

    cfg = tiny(tmp_path / "new", 1)
    env_net = NetworkConfig(62, 9, cfg.actor_hidden, cfg.critic_hidden)
    state = SAC(env_net, cfg.sac).init(jax.random.PRNGKey(0))
    snap = save_snapshot(tmp_path / "snap", state, algo="sac", network=env_net.to_json(),
                         progress={"epoch": 5, "env_steps": 1000, "wall_s": 1.0})
    restored, _ = load_snapshot(snap, state, algo="sac", network=env_net.to_json())
    for x, y in zip(jax.tree.leaves(state), jax.tree.leaves(restored), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    wide = NetworkConfig(62, 9, (64, 64), (64, 64)).to_json()
    with pytest.raises(SnapshotError, match="network .* differs"):
        read_meta(snap, algo="sac", network=wide)
    with pytest.raises(SnapshotError, match="'a2c' cannot continue it"):
        read_meta(snap, algo="a2c", network=env_net.to_json())
    with pytest.raises(SnapshotError, match="is missing"):
        read_meta(tmp_path / "nothing", algo="sac", network=env_net.to_json())
    with pytest.raises(ValueError, match="raise it"):  # 1000 env steps done, 800 asked for
        Run(dataclasses.replace(cfg, warm_start=snap))
    with pytest.raises(ValueError, match="pass one of them"):
        prepare_run_dir(dataclasses.replace(cfg, warm_start=snap, resume=tmp_path / "a"), "smoke")
    with pytest.raises(ValueError, match="no learner snapshot"):
        dataclasses.replace(cfg, warm_start=snap, algo="a2c")
    with pytest.raises(SnapshotError, match="differs"):
        Run(dataclasses.replace(cfg, warm_start=snap, actor_hidden=(64, 64)))
    # settings that change the agent's state (a categorical critic, an actor EMA): refused
    # before anything compiles, the leaf or the learner named
    categorical = dataclasses.replace(cfg.sac, distributional=True, num_atoms=5)
    with pytest.raises(SnapshotError, match=r"has shape \(1,\), this run needs \(5,\)"):
        Run(dataclasses.replace(cfg, warm_start=snap, sac=categorical))
    with pytest.raises(SnapshotError, match="not this learner's state"):
        Run(dataclasses.replace(cfg, warm_start=snap, sac=dataclasses.replace(cfg.sac, ema_decay=0.9)))
    assert not (tmp_path / "new").exists()  # nothing was made for the refused runs
    with pytest.raises(ValueError, match="raise it"):
        check_warm_start(dataclasses.replace(cfg, warm_start=snap))
    # a save stopped between its two files: the params file is of another epoch than the JSON
    meta_path = snap / "agent.json"
    meta_path.write_text(meta_path.read_text().replace('"epoch": 5', '"epoch": 6'))
    with pytest.raises(SnapshotError, match="a save was interrupted"):
        load_snapshot(snap, state, algo="sac", network=env_net.to_json())
    (snap / "agent.msgpack").write_bytes(b"\x00garbage")
    with pytest.raises(SnapshotError, match="corrupt"):
        load_snapshot(snap, state, algo="sac", network=env_net.to_json())


def test_eval_score_ranks_tasks_at_target_before_the_worst_error():
    def m(at, worst):
        return {"eval/tasks_at_target": at, "eval/worst_task_error_cm": worst}

    assert eval_score(m(2, 9.0)) > eval_score(m(1, 1.0)) > eval_score(m(1, 2.0))
    # a diverged episode, or a non-finite error, ranks below any real evaluation
    assert eval_score({**m(12, 0.1), "eval/nonfinite": 1.0}) < eval_score(m(0, 1e6))
    assert eval_score(m(0, float("nan"))) < eval_score(m(0, 1e6))


def test_eta_counts_only_the_steady_epochs():
    from locust_mjx.run.run import eta_text

    assert eta_text([], 10) == "?"  # the first epoch compiles: no estimate from it
    assert eta_text([2.0, 3.0, 100.0], 1800) == "1:30:00"  # the median, 3 s, x 1800 epochs
