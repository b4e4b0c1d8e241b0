"""--sweep: the variants it describes, the errors it names, and that variant k of a sweep trains
exactly as the same config run alone."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx.run import Run
from locust_mjx.sweep import TABLE_NAME, Sweep, apply, parse_items, split_values
from locust_mjx.train_config import SMOKE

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
])
def test_bad_settings_are_named(overrides, message):
    with pytest.raises(ValueError, match=message):
        apply(SMOKE, overrides)


def test_train_py_names_a_bad_sweep_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "train.py", "smoke", "--run-dir", str(tmp_path / "s"),
                           "--sweep", "sac.actor_rate=1,2"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "train.py: --sweep sac.actor_rate: no such setting (see python train.py --help)"]
    assert not (tmp_path / "s").exists()  # nothing written before every variant is checked


def tiny(epochs: int, **kw):
    steps = SMOKE.loop.num_envs * (SMOKE.loop.prefill_steps + epochs * SMOKE.loop.steps_per_epoch)
    return dataclasses.replace(SMOKE, total_env_steps=steps, checkpoint_every=1, progress=False,
                               **kw)


@pytest.mark.timeout(900)
def test_a_variant_trains_as_it_would_alone(tmp_path):
    # the second variant differs in its shapes (batch, n-step window), not only its seed
    variants = tmp_path / "variants.json"
    variants.write_text(json.dumps([{"seed": 0}, {"seed": 1, "sac.batch_size": 32,
                                                  "loop.n_step": 2}]))
    sweep = Sweep(tiny(2, run_dir=tmp_path / "sweep", sweep=(str(variants),)))
    root = sweep.train()
    names = sorted(p.name for p in root.iterdir() if p.is_dir())
    assert names == ["00-seed=0", "01-seed=1-sac.batch_size=32-loop.n_step=2"]
    saved = json.loads((root / "sweep.json").read_text())["variants"]
    assert saved == {names[0]: {"seed": 0}, names[1]: {"seed": 1, "sac.batch_size": 32,
                                                       "loop.n_step": 2}}
    alone = Run(tiny(2, run_dir=tmp_path / "alone", seed=1, loop=dataclasses.replace(
        SMOKE.loop, n_step=2), sac=dataclasses.replace(SMOKE.sac, batch_size=32)))
    alone.train()
    swept = root / names[1]
    for name in ("policy/policy.msgpack", "policy-best/policy.msgpack"):
        assert (swept / name).read_bytes() == (tmp_path / "alone" / name).read_bytes(), name
    timing = ("env_steps_per_s", "grad_steps_per_s", "wall_s")
    # as text, so that a NaN (an epoch in which no episode ended) equals itself
    rows = [json.dumps({k: v for k, v in json.loads(line).items() if k not in timing})
            for path in (swept, tmp_path / "alone")
            for line in (path / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and rows[:2] == rows[2:]
    assert (root / names[0] / "policy/policy.msgpack").read_bytes() != (
        swept / "policy/policy.msgpack").read_bytes()
    table = (root / TABLE_NAME).read_text()
    assert all(f"| {n} | {SMOKE.loop.num_envs * 150} |" in table for n in names)
