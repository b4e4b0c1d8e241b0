"""The shipped walking policy beside the jumping one: both load, and the walker walks 50 cm on
flat ground upright on the first three reporting starts, replayed in CPU MuJoCo
(``evaluate.walking``, the verdict of docs/walking.md), as its reported table says."""

import json
from pathlib import Path

import pytest

from locust_mjx.constants import REPORT_SEEDS
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import metrics
from locust_mjx.evaluate.evaluation import env_config_of
from locust_mjx.evaluate.walking import run_walk_episode
from locust_mjx.learn.policy import Policy

ROOT = Path(__file__).resolve().parents[1]
WALKER = ROOT / "results" / "cpu_walk_64m" / "policy-best"  # docs/walking.md
JUMPER = ROOT / "results" / "gpu_hold20_300m" / "policy-best"  # docs/results.md
SEEDS = range(REPORT_SEEDS.start, REPORT_SEEDS.start + 3)


def test_both_shipped_policies_load_for_their_own_task():
    walker, jumper = Policy(WALKER), Policy(JUMPER)
    assert env_config_of(walker).mode == "walk"
    assert env_config_of(jumper).mode == "jump"


@pytest.fixture(scope="module")
def walks():
    walker = Policy(WALKER)
    twin = CpuLocustEnv(env_config_of(walker))
    return {seed: run_walk_episode(twin, walker, FixedTask("flat", 0.5), seed) for seed in SEEDS}


@pytest.mark.timeout(600)
def test_the_walker_stays_upright_over_50_cm(walks):
    for seed, m in walks.items():
        assert not m.flipped and not m.diverged, seed
        assert m.travelled_m > 0.45, (seed, m.travelled_m)
        assert m.min_height >= metrics.WALK_MIN_HEIGHT, (seed, m.min_height)
        assert max(m.max_roll_deg, m.max_pitch_deg) < 30.0, seed
        assert m.walked, (seed, m.to_dict())


def test_the_walks_repeat_the_reported_episodes(walks):
    reported = {(e["distance_m"], e["seed"]): e for e in json.loads(
        (WALKER.parent / "eval" / "walking.json").read_text())["episodes"]}
    for seed, m in walks.items():
        ref = reported[(0.5, seed)]
        assert m.walked == ref["walked"] and m.flipped == ref["flipped"], seed
        assert m.error_cm == pytest.approx(ref["error_cm"], abs=0.5), seed
