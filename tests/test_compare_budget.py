"""The comparison at equal wall clock (``compare --budget-min``) without training anything: what
counts as finished, what a resumed sweep of seeds is given, and PPO stopping at its time limit
inside brax's loop (brax's loop replaced by one that calls back as it does)."""

import json
import types
from pathlib import Path

import pytest

from locust_mjx.run import compare


def logged(run_dir: Path, rows: list[tuple[int, float]], policy: bool = True) -> Path:
    run_dir.mkdir(parents=True)
    (run_dir / "metrics.jsonl").write_text("".join(
        json.dumps({"env_steps": e, "wall_s": w}) + "\n" for e, w in rows))
    if policy:
        (run_dir / "policy").mkdir()
    return run_dir


def test_a_run_that_used_its_time_is_finished(tmp_path):
    run = logged(tmp_path / "a", [(100, 10.0), (200, 61.5)])
    assert not compare.finished(run, 1000)  # by env steps it stopped early
    assert compare.finished(run, 1000, limit_s=60.0)  # it stopped at the first epoch past 60 s
    assert not compare.finished(run, 1000, limit_s=120.0)
    assert compare.finished(run, 200)
    killed = logged(tmp_path / "b", [(100, 70.0)], policy=False)  # no export: it did not end
    assert not compare.finished(killed, 100, limit_s=60.0)
    assert compare.used_s(run) == 61.5 and compare.used_s(tmp_path / "none") == 0.0
    assert compare.remaining_min(120.0, 61.5) == pytest.approx(58.5 / 60)
    assert compare.remaining_min(60.0, 61.5) == 0.0 and compare.remaining_min(None, 5.0) is None


def sweep_dir(root: Path, walls: list[float], policy: list[bool]) -> list[Path]:
    names = [f"{i:02d}-seed={i}" for i in range(len(walls))]
    dirs = [logged(root / n, [(50, w / 2), (100, w)], p)
            for n, w, p in zip(names, walls, policy, strict=True)]
    (root / "sweep.json").write_text(json.dumps({"base": {}, "variants": {n: {"seed": i} for i, n
                                                                           in enumerate(names)}}))
    return dirs


class FakeSweep:
    made: list = []

    def __init__(self, cfg, preset):
        FakeSweep.made.append(cfg)
        self.runs = [types.SimpleNamespace(run_dir=cfg.run_dir)]

    def train(self):
        return None


@pytest.fixture
def fake_sweep(monkeypatch):
    import locust_mjx.run.sweep as sweep

    FakeSweep.made = []
    monkeypatch.setattr(sweep, "Sweep", FakeSweep)
    return FakeSweep.made


def cfg(**kw):
    from locust_mjx.run.config import PRESETS

    return PRESETS["smoke"][1].__class__(**{**PRESETS["smoke"][1].__dict__, **kw})


def test_a_stopped_sweep_of_seeds_resumes_for_what_is_left(tmp_path, fake_sweep):
    # killed 100 s into a 5-minute budget: the variants logged up to 100 s, none exported
    dirs = sweep_dir(tmp_path / "sac", [100.0, 96.0], [False, False])
    got = compare.train_together(cfg(total_env_steps=10**6), 2, tmp_path / "sac", 5.0, "smoke")
    assert got == dirs
    (resumed,) = fake_sweep
    assert resumed.resume == tmp_path / "sac"
    assert resumed.time_limit_min == pytest.approx((300 - 100) / 60)


def test_a_sweep_that_used_its_budget_is_kept(tmp_path, fake_sweep):
    sweep_dir(tmp_path / "sac", [301.0, 301.0], [True, True])
    compare.train_together(cfg(total_env_steps=10**6), 2, tmp_path / "sac", 5.0, "smoke")
    assert fake_sweep == []
    with pytest.raises(ValueError, match="not --seeds 3"):
        compare.train_together(cfg(), 3, tmp_path / "sac", 5.0, "smoke")


def test_a_new_sweep_of_seeds_gets_the_whole_budget(tmp_path, fake_sweep):
    assert compare.train_together(cfg(), 3, tmp_path / "sac", 4.5, "smoke") == [tmp_path / "sac"]
    (new,) = fake_sweep
    assert new.sweep == ("seed=0,1,2",) and new.time_limit_min == 4.5
    assert new.run_dir == tmp_path / "sac" and new.resume is None


def test_ppo_stops_at_the_first_point_past_its_time_limit(tmp_path, monkeypatch):
    """brax hands the policy over at every point and its metrics after it; the run ends at the
    first point whose metrics come past the limit, exporting the policy of that point."""
    from locust_mjx.learn.learners import ppo as ppo_learner

    clock = iter([0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0])
    monkeypatch.setattr(ppo_learner.time, "perf_counter", lambda: next(clock))

    def brax_loop(env, cfg, net, episode, total, seed, on_policy, on_metrics, *, num_envs):
        on_policy(0, "policy@0")
        for step in (100, 200, 300, 400):
            on_policy(step, f"policy@{step}")
            on_metrics(step, {"training/sps": 1.0})
        return "policy@final"

    monkeypatch.setattr(ppo_learner.ppo, "train", brax_loop)
    rows, exported = [], []
    run = types.SimpleNamespace(
        cfg=types.SimpleNamespace(resume=None, time_limit_min=0.5, ppo=None, total_env_steps=400,
                                  seed=0, env=types.SimpleNamespace(episode_steps=lambda: 10),
                                  loop=types.SimpleNamespace(num_envs=1)),
        run_dir=tmp_path, env=None, net=None, evaluate=lambda carry: {"eval/return": 1.0},
        _log=lambda writer, log, row: rows.append(dict(row)),
        export=lambda carry: exported.append(carry.agent),
        checkpoints=types.SimpleNamespace(close=lambda: None))
    monkeypatch.setattr(ppo_learner.jax, "device_get", lambda x: x)
    ppo_learner.train(run)
    # clock: start 0; point 0 at 10 s; point 100 at 20 s, its metrics at 30 s (not past the
    # limit of 30 s); point 200 at 40 s, its metrics at 50 s: past it, the run ends there
    assert [r["env_steps"] for r in rows] == [0, 100, 200]
    assert rows[-1]["wall_s"] == 50.0 and exported == ["policy@200"]
    run.cfg.time_limit_min = None
    clock = iter(range(0, 1000, 10))
    monkeypatch.setattr(ppo_learner.time, "perf_counter", lambda: float(next(clock)))
    rows.clear(), exported.clear()
    ppo_learner.train(run)
    assert [r["env_steps"] for r in rows][-1] == 400 and exported == ["policy@final"]


def test_variants_name_each_learners_tries_alike(tmp_path):
    path = tmp_path / "v.json"
    path.write_text(json.dumps({"sac": [{}, {"sac.actor_lr": 3e-4}],
                                "ppo": [{"ppo.learning_rate": 1e-4}, {}]}))
    assert compare.parse_variants(path, ["sac", "ppo"]) == {
        "sac": ("sac", {}), "sac@1": ("sac", {"sac.actor_lr": 3e-4}),
        "ppo@0": ("ppo", {"ppo.learning_rate": 1e-4}), "ppo": ("ppo", {})}
    assert compare.parse_variants(None, ["a2c"]) == {"a2c": ("a2c", {})}
    for bad, why in (({"sac": [{}, {"sac.actor_lr": 3e-4}], "ppo": [{}]}, "same number"),
                     ({"sac": [{}]}, "none for \\['ppo'\\]"), ({"sac": [{}, {}], "ppo": [{}, {}]},
                                                              "default settings twice"),
                     ([{}], "expected")):
        path.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=why):
            compare.parse_variants(path, ["sac", "ppo"])


def test_a_bad_variants_file_is_one_line_before_anything_trains(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "v.json"
    path.write_text(json.dumps({"ddpg": [{"ddpg.no_such": 1}]}))
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.run.compare", "--algos", "ddpg",
                           "--seeds", "1", "--variants", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and proc.stderr.strip().count("\n") == 0
    assert "ddpg.no_such" in proc.stderr and "no such setting" in proc.stderr
    assert not (tmp_path / "o").exists()  # nothing made, nothing trained


def test_the_variant_with_the_lowest_final_in_training_error_is_picked(tmp_path):
    from locust_mjx.evaluate.comparison import picked_variants

    finals = {"sac": 4.0, "sac@1": 2.5, "ppo": 9.0}
    summary = {
        "variants": {"sac": {"algo": "sac"}, "sac@1": {"algo": "sac"}, "ppo": {"algo": "ppo"}},
        "algos": {n: {"final": {"landing_error_cm_mean": v}} for n, v in finals.items()}}
    assert picked_variants(summary) == {"sac": "sac@1"}  # ppo was tried one way only


def test_the_docs_example_of_variants_applies_to_every_learner(tmp_path):
    import re

    from locust_mjx.run.config import PRESETS
    from locust_mjx.run.sweep import apply

    text = (Path(__file__).resolve().parents[1] / "docs" / "training.md").read_text()
    example = re.search(r"`tune.json` lists.*?```json\n(.*?)```", text, re.S).group(1)
    (tmp_path / "tune.json").write_text(example)
    algos = ["sac", "jca-star", "ddpg", "a2c", "ppo"]
    variants = compare.parse_variants(tmp_path / "tune.json", algos)
    assert len(variants) == 10
    base = PRESETS["fast"][1]
    for name, (algo, settings) in variants.items():
        cfg = apply(base.__class__(**{**base.__dict__, "algo": algo}), settings)
        for dotted, value in settings.items():
            section, field = dotted.split(".")
            assert getattr(getattr(cfg, section), field) == value, name
