"""The aim correction's start-yaw gain (locust_mjx.evaluate.aim, ``yaw_gain``): its file
round trip, the sideways shift eval.py shows for a turned start, and its fit by yaw rounds."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from test_aim import Recorder, ShownTarget

from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import aim as A
from locust_mjx.evaluate import aim_fit as AF


def test_the_start_yaw_gain_round_trips_and_older_files_have_none(tmp_path):
    aim = A.Aim({"up": (0.5,)}, {"up": (0.01,)}, {"rounds": 1}, {"up": (0.0,)}, yaw_gain=-0.6)
    assert aim.to_json()["yaw_gain"] == -0.6
    path = tmp_path / "aim.json"
    path.write_text(json.dumps(aim.to_json()))
    assert A.Aim.load(path) == aim
    older = {**aim.to_json(), "format": "locust-mjx-aim/2"}  # before the yaw gain: none read
    path.write_text(json.dumps(older))
    assert A.Aim.load(path).yaw_gain == 0.0
    assert A.Aim.load(path).across == aim.across
    with pytest.raises(A.AimError, match="yaw_gain nan is not finite"):
        A.Aim({"up": (0.5,)}, {"up": (0.0,)}, yaw_gain=float("nan"))


def test_eval_moves_the_target_across_by_the_start_yaw_it_reads():
    """The sideways shift is yaw_gain x the start's yaw x distance, the yaw as the CPU twin's
    reset of that seed sets it (spread.start_yaws), held for the whole episode."""
    from locust_mjx.env.config import EnvConfig
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.evaluate.evaluation import run_episode
    from locust_mjx.evaluate.spread import start_yaws

    class RecorderY(Recorder):
        def __call__(self, obs):
            self.seen.append(float(obs[A.TARGET_Y]))
            return np.zeros(9, np.float32)

    cfg = EnvConfig(episode_seconds=0.05)
    twin, task = CpuLocustEnv(cfg), FixedTask("down", 0.6)
    yaw = start_yaws([5], cfg)[5]
    assert abs(yaw) > 0.005
    plain, moved = RecorderY(), RecorderY()
    a = run_episode(twin, plain, task, seed=5, aim_dy=0.01)
    b = run_episode(twin, moved, task, seed=5, aim_dy=0.01, yaw_gain=-0.7)
    np.testing.assert_allclose(np.array(moved.seen) - np.array(plain.seen),
                               -0.7 * yaw * 0.6, atol=1e-6)
    assert b.to_dict()["aim_dy_m"] == pytest.approx(0.01 - 0.7 * yaw * 0.6)
    assert b.metrics.target_y == a.metrics.target_y


def test_after_the_hold_the_shift_follows_the_yaw_the_policy_first_acts_on():
    """With ``yaw_after_hold`` the yaw part of the shift is set at the first observation after
    the hold, from the yaw there (spread.start_yaws after the hold); during the hold, whose
    actions are the hold PD's, the policy is shown the target moved by the fixed shift only."""
    from locust_mjx.env.config import EnvConfig
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.evaluate.evaluation import run_episode
    from locust_mjx.evaluate.spread import start_yaws

    class RecorderY(Recorder):
        def __call__(self, obs):
            self.seen.append(float(obs[A.TARGET_Y]))
            return np.zeros(9, np.float32)

    hold = 8
    cfg = EnvConfig(episode_seconds=0.15, hold_steps=hold)
    twin, task = CpuLocustEnv(cfg), FixedTask("down", 0.6)
    at_reset, after = start_yaws([10005], cfg)[10005], start_yaws([10005], cfg, after_hold=True)[10005]
    assert abs(after - at_reset) > 0.01  # the hold turns this start
    plain, moved = RecorderY(), RecorderY()
    run_episode(twin, plain, task, seed=10005, aim_dy=0.01)
    b = run_episode(twin, moved, task, seed=10005, aim_dy=0.01, yaw_gain=-0.7,
                    yaw_after_hold=True)
    shown = np.array(moved.seen) - np.array(plain.seen)
    np.testing.assert_allclose(shown[:hold], 0.0, atol=1e-6)
    # read from the float32 observation of a twin that ran an episode before: 0.1 mm, where the
    # reset's yaw would be millimetres off
    np.testing.assert_allclose(shown[hold:], -0.7 * after * 0.6, atol=1e-4)
    assert abs(-0.7 * (after - at_reset) * 0.6) > 20 * 1e-4
    assert b.to_dict()["aim_dy_m"] == pytest.approx(0.01 - 0.7 * after * 0.6, abs=1e-4)


def test_yaw_rounds_fit_the_share_of_the_yaw_left_uncorrected(monkeypatch):
    """A plant whose sideways landing is 0.5 x yaw x distance, plus 0.75 x the sideways shift
    shown: the yaw gain that cancels it is -0.5 / 0.75, and the rounds reach it on new seeds."""
    from locust_mjx.evaluate import evaluation, spread

    def yaw_of(seed):
        return 0.05 * np.sin(1.7 * seed)

    calls = []

    def run_episode(twin, policy, task, seed, aim_dx=0.0, aim_dy=0.0, yaw_gain=0.0,
                    yaw_after_hold=False):
        calls.append(seed)
        shown = aim_dy + yaw_gain * yaw_of(seed) * task.distance
        land_y = 0.5 * yaw_of(seed) * task.distance + 0.75 * shown + 0.004
        metrics = SimpleNamespace(landing_x=task.distance + aim_dx, target_x=task.distance,
                                  landing_y=land_y, target_y=0.0)
        row = {"task": {"kind": task.kind, "distance": task.distance}, "seed": seed,
               "landing_x": metrics.landing_x, "target_x": task.distance,
               "landing_y": land_y, "target_y": 0.0}
        return SimpleNamespace(metrics=metrics, to_dict=lambda: row)

    monkeypatch.setattr(evaluation, "run_episode", run_episode)
    monkeypatch.setattr(spread, "start_yaws",
                        lambda seeds, cfg=None, after_hold=False: {s: yaw_of(s) for s in seeds})
    aim = AF.fit(ShownTarget(), ["over"], [0.5, 0.7], seeds=6, rounds=2, seed=1000,
                 simulator="cpu", across_gain=0.75, yaw_rounds=3)
    # each round's slope is of the misses about each task's mean on the yaws of 6 seeds, a
    # little under the plant's 0.5; the rounds still close on the gain that cancels it
    assert aim.yaw_gain == pytest.approx(-0.5 / 0.75, rel=1e-4)
    slopes = aim.fitted["yaw_slope_per_round"]
    assert slopes[0] == pytest.approx(0.5, rel=0.1) and abs(slopes[2]) < 1e-4
    # the static rounds on 1000-1011, the yaw rounds on the next seeds, 6 a task and round
    assert sorted(set(calls)) == list(range(1000, 1000 + 6 * 5))
    assert aim.cpu_seeds() == range(1000, 1030)
    # the plant follows 0.75 of the shift: a share of 0.5 overshoots, round by round, toward
    # the same gain
    shared = AF.fit(ShownTarget(), ["over"], [0.5, 0.7], seeds=6, rounds=2, seed=1000,
                    simulator="cpu", across_gain=0.75, yaw_rounds=8, yaw_share=0.5)
    assert shared.fitted["yaw_share"] == 0.5
    assert shared.yaw_gain == pytest.approx(-0.5 / 0.75, rel=1e-2)
    assert shared.fitted["yaw_slope_per_round"][1] == pytest.approx(-0.25, rel=0.15)
    with pytest.raises(ValueError, match="yaw_share = 0.0 must be in"):
        AF.fit(ShownTarget(), ["over"], [0.5], seeds=2, rounds=1, simulator="cpu",
               across_gain=0.5, yaw_rounds=1, yaw_share=0.0)
    with pytest.raises(ValueError, match="--yaw-rounds fits in the CPU twin"):
        AF.fit(ShownTarget(), ["over"], [0.5], seeds=2, rounds=1, yaw_rounds=1)
    with pytest.raises(ValueError, match="give --yaw-rounds too"):
        AF.fit(ShownTarget(), ["over"], [0.5], seeds=2, rounds=1, simulator="cpu",
               across_gain=0.5, yaw_after_hold=True)
