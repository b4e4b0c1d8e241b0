"""tools/miss_scatter.py's statistics on made-up episodes whose answers are known."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from locust_mjx.env.tasks import FixedTask

_spec = importlib.util.spec_from_file_location(
    "miss_scatter", Path(__file__).resolve().parents[1] / "tools" / "miss_scatter.py")
ms = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ms)


def made_up(rng, count, bias):
    """Initial states with noise in every slot but the torso - start position (0 at a reset);
    misses: along x a fixed linear function of the state plus a per-task bias, across noise."""
    states = rng.normal(size=(count, ms.N_STATE)) * 0.01
    states[:, :3] = 0.0
    w = np.linspace(-1.0, 1.0, ms.N_STATE)
    misses = np.stack([states @ w + bias, rng.normal(size=count) * 0.01], axis=1)
    return states, misses


def test_ridge_r2_finds_a_linear_miss_and_not_noise():
    rng = np.random.default_rng(0)
    fit = [made_up(rng, 1000, b) for b in (0.0, 0.05)]
    test = [made_up(rng, 200, b) for b in (-0.02, 0.1)]  # new biases: only the spread is fitted
    along, across = ms.ridge_r2(fit, test, [0.4, 0.7], lam=1.0)
    assert along == pytest.approx(1.0, abs=1e-3)
    assert -0.1 < across < 0.05


def test_ridge_r2_finds_a_sensitivity_that_grows_with_distance():
    rng = np.random.default_rng(2)
    distances = [0.4, 0.7]
    w = np.linspace(-1.0, 1.0, ms.N_STATE)

    def task(d, count):
        states, _ = made_up(rng, count, 0.0)
        return states, np.stack([d * (states @ w), rng.normal(size=count) * 0.01], axis=1)

    fit = [task(d, 400) for d in distances]
    test = [task(d, 200) for d in distances]
    assert ms.ridge_r2(fit, test, distances, lam=1.0)[0] == pytest.approx(1.0, abs=1e-3)


def yawed(yaw):
    """Initial states, zero but for a quaternion turned by ``yaw`` (rad) about z."""
    states = np.zeros((len(yaw), ms.N_STATE))
    quat = 3  # the quaternion follows the 3 position slots
    states[:, quat], states[:, quat + 3] = np.cos(yaw / 2), np.sin(yaw / 2)
    return states


def test_yaw_slope_of_a_kept_heading_error():
    rng = np.random.default_rng(1)
    tasks = [FixedTask("over", 0.4), FixedTask("over", 0.7)]
    per_task = []
    for task in tasks:
        yaw = rng.normal(size=50) * 0.03
        states = yawed(yaw)
        # half the initial heading error kept over the jump, plus a sideways offset of 1 cm
        misses = np.stack([np.zeros(50), 0.5 * task.distance * yaw + 0.01], axis=1)
        per_task.append((states, misses))
    slope, yaw_sd = ms.yaw_slope(per_task, tasks)
    assert slope == pytest.approx(0.5, abs=1e-9)
    yaws = np.concatenate([2 * np.arctan2(s[:, 6], s[:, 3]) for s, _ in per_task])
    assert yaw_sd == pytest.approx(np.concatenate([y - y.mean() for y in np.split(yaws, 2)]).std())


def test_the_initial_state_is_the_one_the_policy_first_acts_on():
    """With a hold, the state the policy's first real action sees (its call number hold_steps,
    after that many held steps), not the reset's."""
    from types import SimpleNamespace

    from locust_mjx.env.config import EnvConfig
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.env.features import OBS_SIZE
    from locust_mjx.evaluate import evaluation

    task = FixedTask("down", 0.5)
    seen = []

    def policy(obs):
        seen.append(np.asarray(obs).copy())
        return np.full(9, 0.3)

    policy.net = SimpleNamespace(obs_size=OBS_SIZE)
    for hold in (0, 3):
        twin = CpuLocustEnv(EnvConfig(hold_steps=hold, episode_seconds=0.06))
        seen.clear()
        evaluation.run_episode(twin, policy, task, seed=4)
        state = ms.initial_state(twin, task, seed=4)
        np.testing.assert_array_equal(state[:ms.N_OBS_HEAD], seen[hold][:ms.N_OBS_HEAD])
        assert not np.array_equal(state[:ms.N_OBS_HEAD], seen[hold + 1][:ms.N_OBS_HEAD])


def _turned(rng, tasks, count, shortfall, odd=0.0):
    """Made-up episodes whose along-x miss is ``shortfall`` x distance x turn^2 + ``odd`` x
    distance x turn, the turn being the yaw from its task's mean (each task has its own), plus
    0.1 mm noise and a per-task bias the fit must ignore. The yaws come in mirrored pairs
    about that mean, so a miss odd in the turn has no even part at all."""
    per_task = []
    for k, task in enumerate(tasks):
        half = rng.normal(size=count // 2) * 0.04
        turn = np.concatenate([half, -half])
        states = yawed(0.02 * (k + 1) + turn)
        along = task.distance * (shortfall * turn ** 2 + odd * turn) + 0.01 * k
        along += rng.normal(size=count) * 1e-4
        per_task.append((states, np.stack([along, np.zeros(count)], axis=1)))
    return per_task


def test_yaw_shortfall_finds_a_turn_that_costs_distance_either_way():
    rng = np.random.default_rng(3)
    tasks = [FixedTask("down", 0.4), FixedTask("down", 0.7)]
    # -10 per rad^2: a 3 degree turn costs 1.9 cm at 70 cm, against 0.1 mm of noise
    short_fit, short_test = _turned(rng, tasks, 400, -10.0), _turned(rng, tasks, 100, -10.0)
    slope, r2 = ms.yaw_shortfall(short_fit, short_test, tasks)
    assert slope == pytest.approx(-10.0, rel=0.01)
    assert r2 > 0.99
    # a miss odd in the turn (long one way, short the other) has no such part
    odd_fit, odd_test = (_turned(rng, tasks, n, 0.0, odd=0.5) for n in (400, 100))
    slope, r2 = ms.yaw_shortfall(odd_fit, odd_test, tasks)
    assert abs(slope) < 0.05 and r2 < 0.01
    # the R^2 is the unseen starts': a slope fitted where turns cost distance explains nothing
    # where they do not
    assert ms.yaw_shortfall(short_fit, odd_test, tasks)[1] < 0
