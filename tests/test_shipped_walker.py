"""The shipped walking policy beside the jumping one: both load, and the walker walks 50 cm on
flat ground upright on the first three reporting starts, replayed in CPU MuJoCo
(``evaluate.walking``, the verdict of docs/walking.md), as its reported table says."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx.constants import REPORT_SEEDS
from locust_mjx.evaluate import metrics
from locust_mjx.evaluate.evaluation import env_config_of
from locust_mjx.learn.policy import Policy

ROOT = Path(__file__).resolve().parents[1]
WALKER = ROOT / "results" / "cpu_walk_109m" / "policy-best"  # docs/walking.md
JUMPER = ROOT / "results" / "gpu_fast_c51_s1_h200" / "policy"  # docs/results.md
SEEDS = range(REPORT_SEEDS.start, REPORT_SEEDS.start + 3)


def test_both_shipped_policies_load_for_their_own_task():
    walker, jumper = Policy(WALKER), Policy(JUMPER)
    assert env_config_of(walker).mode == "walk"
    assert env_config_of(jumper).mode == "jump"


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    """The walker over 50 cm on the first three reporting starts, replayed by the walking
    command as its table was made (XLA's default optimisation). The tests' own XLA flags
    (conftest: optimisation level 0) round differently, and over 1,200 control steps of
    contacts that moves this walker's end points (by 1.4, 0.6 and 1.7 cm on these starts), so
    the replay runs in a process of its own with the flag left out."""
    out = tmp_path_factory.mktemp("walks") / "walking.json"
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split()
                     if not f.startswith("--xla_backend_optimization_level"))
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.walking", str(WALKER),
                           "--distances", "0.5", "--seeds", str(len(SEEDS)), "--first-seed",
                           str(SEEDS.start), "--json", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "XLA_FLAGS": flags})
    assert proc.returncode == 0, proc.stderr[-2000:]
    return {e["seed"]: e for e in json.loads(out.read_text())["episodes"]}


@pytest.mark.timeout(600)
def test_the_walker_stays_upright_over_50_cm(walks):
    assert sorted(walks) == list(SEEDS)
    for seed, m in walks.items():
        assert not m["flipped"] and not m["diverged"], seed
        assert m["travelled_m"] > 0.45, (seed, m["travelled_m"])
        assert m["min_height"] >= metrics.WALK_MIN_HEIGHT, (seed, m["min_height"])
        assert max(m["max_roll_deg"], m["max_pitch_deg"]) < 30.0, seed
        assert m["walked"], (seed, m)


def test_the_walks_repeat_the_reported_episodes(walks):
    reported = {(e["distance_m"], e["seed"]): e for e in json.loads(
        (WALKER.parent / "eval" / "walking.json").read_text())["episodes"]}
    for seed, m in walks.items():
        ref = reported[(0.5, seed)]
        assert m["walked"] == ref["walked"] and m["flipped"] == ref["flipped"], seed
        assert m["error_cm"] == pytest.approx(ref["error_cm"], abs=0.5), seed


def test_docs_show_the_walkers_reported_table_and_its_energy_comparison():
    """The walking table and the energy tables in the README of the run and in docs/walking.md
    are the files' own, every saving is meaningful, and the savings the prose gives are the
    file's."""
    from locust_mjx.evaluate import energy, walking

    run = WALKER.parent
    table = walking.table_markdown(json.loads((run / "eval" / "walking.json").read_text())["summary"])
    report = json.loads((run / "energy" / "energy.json").read_text())
    tables = energy.tables_markdown(report["rows"], report["savings"], report["min_cover"])
    docs = (ROOT / "docs" / "walking.md").read_text()
    for text in (docs, (run / "README.md").read_text()):
        assert table in text and tables.strip() in text
    assert report["walk"].endswith("cpu_walk_109m/policy-best")
    # the jumping side is the shipped jumping policy (tests/test_shipped_policy.py)
    assert report["jump"] == str(JUMPER.relative_to(ROOT))
    scalar = json.loads((ROOT / "results" / "gpu_fast_landing_h100" / "energy_walk109m"
                         / "energy.json").read_text())
    assert scalar["walk"] == report["walk"] and scalar["seeds"] == report["seeds"]
    scalar_savings = sorted(round(100 * s["saving"]) for s in scalar["savings"])
    low, high = scalar_savings[0], scalar_savings[-1]
    assert f"saved {low}-{high}%" in docs  # the scalar critic's jumps against the same walker
    assert all(s["meaningful"] for s in report["savings"])
    savings = sorted(round(100 * s["saving"]) for s in report["savings"])
    assert f"{savings[0]}-{savings[-1]}% less energy" in docs
    readme = (ROOT / "README.md").read_text()
    assert "results/cpu_walk_109m" in readme and f"{savings[0]}-{savings[-1]}% less energy" in readme
