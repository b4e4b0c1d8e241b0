"""tools/start_settle.py: the start's foot clearance and its settling under the hold PD."""

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from locust_mjx import constants as C
from locust_mjx.env.config import EnvConfig, InitNoise
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask

_spec = importlib.util.spec_from_file_location(
    "start_settle", Path(__file__).resolve().parents[1] / "tools" / "start_settle.py")
ss = importlib.util.module_from_spec(_spec)
sys.modules["start_settle"] = ss  # its dataclass looks itself up there
_spec.loader.exec_module(ss)

TASK = FixedTask("down", 0.5)  # starts on the platform, so the support is not the floor


@pytest.fixture(scope="module")
def twin():
    names = [f.name for f in dataclasses.fields(InitNoise)]
    tilt_only = InitNoise(**{**dict.fromkeys(names, 0.0), "tilt": 0.02})
    return CpuLocustEnv(EnvConfig(noise=tilt_only, hold_steps=30))


def test_clearance_is_the_lowest_sphere_foot_above_the_platform_top(twin):
    start = ss.run_start(twin, TASK, seed=3)
    twin.reset(ss.jax.random.PRNGKey(3), TASK.to_task())  # the same start, before any step
    feet = [twin.model.geom(n) for n in C.FOOT_GEOMS]
    by_hand = min(twin.data.geom_xpos[g.id, 2] - g.size[0] for g in feet) - twin.info["start_pos"][2]
    assert start.clearance_m == pytest.approx(by_hand, abs=1e-6)
    assert 0.0 < start.clearance_m < 0.1 * 0.02  # lifted by no more than the reset's lift


def test_the_tilted_start_comes_down_on_all_six_feet_and_comes_to_rest(twin):
    start = ss.run_start(twin, TASK, seed=3)
    assert len(start.feet_down) == len(start.speed) == 30
    assert start.feet_down[-1] == 6 and start.speed[-1] < 0.009
    step = ss.settle_step(start, 0.009)
    assert step is not None and 1 < step <= 30


def _start(down, speed):
    return ss.Start(TASK, 0, 0.001, down, speed)


def test_settle_step_is_the_first_step_from_which_it_stays_calm():
    assert ss.settle_step(_start([4, 6, 5, 6, 6], [0.0] * 5), 0.01) == 4
    assert ss.settle_step(_start([6] * 5, [0.02, 0.0, 0.02, 0.0, 0.0]), 0.01) == 4
    assert ss.settle_step(_start([6] * 3, [0.0] * 3), 0.01) == 1
    assert ss.settle_step(_start([6, 6, 5], [0.0] * 3), 0.01) is None


def test_summary_counts_unsettled_starts_and_reads_the_given_step():
    starts = [_start([4, 6, 6], [0.03, 0.0, 0.0]), _start([5, 6, 5], [0.02, 0.0, 0.0])]
    row, = ss.summarize(starts, 0.01, at=1)
    assert row["fewest_feet_down"] == 4 and row["fastest_cm_s"] == pytest.approx(3.0)
    assert row["unsettled"] == 1 and row["settle_median"] is None
    assert "1 of 2 not by the end" in ss.markdown([row], 0.01)
    row, = ss.summarize(starts[:1], 0.01, at=2)
    assert row["settle_median"] == row["settle_max"] == 2 and np.isclose(row["clearance_max_mm"], 1)
