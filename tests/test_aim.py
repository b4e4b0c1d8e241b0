"""The aim correction (locust_mjx.evaluate.aim): where it moves the target, how it interpolates, how its
fixed point converges, and that eval.py shows the policy the moved target but measures the
landing from the real one."""

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import aim as A
from locust_mjx.evaluate import aim_fit as AF

ROOT = Path(__file__).resolve().parents[1]


def test_shift_moves_only_the_target_x():
    # position 3, quat 4, lin_vel 3, ang_vel 3, joint_pos 9, joint_vel 9: target x is entry 31
    assert A.TARGET_X == 31 and A.TARGET_SCALE == 1.0
    obs = np.random.default_rng(0).normal(size=(2, 62)).astype(np.float32)
    before = obs.copy()
    for shifted in (A.shift_target(obs, 0.03), np.asarray(A.shift_target(jnp.asarray(obs), 0.03))):
        diff = shifted - obs
        assert diff[:, 31] == pytest.approx([0.03, 0.03], abs=1e-6)
        assert np.count_nonzero(diff) == 2
    assert np.array_equal(obs, before)  # the caller's array is left alone


def test_offsets_interpolate_and_hold_beyond_the_ends():
    aim = A.Aim({"over": (0.4, 0.6)}, {"over": (0.01, 0.03)})
    assert aim.offset(FixedTask("over", 0.5)) == pytest.approx(0.02)
    assert aim.offset(FixedTask("over", 0.3)) == pytest.approx(0.01)
    assert aim.offset(FixedTask("over", 0.8)) == pytest.approx(0.03)
    with pytest.raises(A.AimError, match="not for 'up'"):
        aim.offset(FixedTask("up", 0.5))


def test_aim_file_round_trip_and_errors(tmp_path):
    aim = A.Aim({"down": (0.4, 0.7)}, {"down": (0.02, -0.01)}, {"seeds": 4})
    path = tmp_path / "aim.json"
    path.write_text(json.dumps(aim.to_json()))
    assert A.Aim.load(path) == aim
    with pytest.raises(A.AimError, match="missing"):
        A.Aim.load(tmp_path / "none.json")
    path.write_text(json.dumps({**aim.to_json(), "format": "other/1"}))
    with pytest.raises(A.AimError, match="format 'other/1'"):
        A.Aim.load(path)
    bad = aim.to_json()
    bad["types"]["down"]["distance_m"] = [0.7, 0.4]
    path.write_text(json.dumps(bad))
    with pytest.raises(A.AimError, match="do not increase"):
        A.Aim.load(path)
    bad["types"]["down"] = {"distance_m": [0.4], "offset_m": [0.0, 1.0]}
    path.write_text(json.dumps(bad))
    with pytest.raises(A.AimError, match="1 distances and 2 offsets"):
        A.Aim.load(path)


def test_eval_names_a_cpu_fit_that_saw_its_seeds(capsys):
    from locust_mjx.evaluate.cli import warn_seed_overlap

    shifts = ({"up": (0.5,)}, {"up": (0.0,)})
    cpu = A.Aim(*shifts, {"simulator": "cpu", "seed": 8, "seeds": 2, "rounds": 3})
    assert cpu.cpu_seeds() == range(8, 14)
    warn_seed_overlap(cpu, range(8))  # eval seeds 0-7: none of 8-13
    assert capsys.readouterr().err == ""
    warn_seed_overlap(cpu, range(10))  # 8 and 9 were the fit's
    assert "seeds 8-13, 2 of this run's seeds 0-9" in capsys.readouterr().err
    mjx = A.Aim(*shifts, {"simulator": "mjx", "seed": 0, "seeds": 16, "rounds": 3})
    assert mjx.cpu_seeds() == range(0)  # MJX noise keys are not CPU episode seeds
    warn_seed_overlap(mjx, range(10))
    assert capsys.readouterr().err == ""


def test_fixed_point_on_a_linear_plant():
    """Miss = gain * shift + bias: after k rounds from 0 the shift is -bias / gain times
    (1 - (1 - gain)^k), by hand; it converges for 0 < gain < 2."""
    gain, bias = np.array([0.8, 1.3]), np.array([-0.03, 0.01])
    shift, misses, _ = AF.fixed_point(lambda s: gain * s + bias, np.zeros(2), rounds=4)
    np.testing.assert_allclose(shift, -bias / gain * (1 - (1 - gain) ** 4))
    np.testing.assert_allclose(misses[0], bias)
    assert np.all(np.abs(misses[-1]) < np.abs(misses[0]) / 10)


class ShownTarget:
    """A stand-in policy whose every action is the target x it is shown."""

    params = None

    def __init__(self):
        from locust_mjx.core.serialize import to_json
        from locust_mjx.env.config import EnvConfig

        self.env_config = to_json(EnvConfig())

    def apply(self, params, obs):
        return jnp.full(9, obs[A.TARGET_X])


def plant(gain, nonfinite=0.0):
    """episode_ends for a plant whose miss is gain x the target x shown (from 0) plus a bias
    known per task, -0.05 x distance + 0.015 x type index."""
    def episode_ends(env, act, tasks, key, episode_length):
        shown = act(jnp.zeros((tasks.kind.shape[0], 62)))[:, 0]
        return {"overshoot": gain * shown - 0.05 * tasks.distance + 0.015 * tasks.kind,
                "nonfinite": jnp.full(tasks.kind.shape, nonfinite)}
    return episode_ends


def test_fit_drives_each_task_to_its_own_fixed_point(monkeypatch):
    """Through mjx_miss and fit: the shifts reach the observation, in the task order of the
    batch, and converge to -bias / gain per task."""
    from locust_mjx.env import scene
    from locust_mjx.evaluate import mjx as mjx_eval

    monkeypatch.setattr(mjx_eval, "episode_ends", plant(0.8))
    aim = AF.fit(ShownTarget(), ["up", "over"], [0.6, 0.4], seeds=3, rounds=8)
    assert aim.distances == {"up": (0.4, 0.6), "over": (0.4, 0.6)}
    for kind in ("up", "over"):
        bias = -0.05 * np.array([0.4, 0.6]) + 0.015 * scene.TASK_TYPES.index(kind)
        np.testing.assert_allclose(aim.offsets[kind], -bias / 0.8 * (1 - 0.2**8), rtol=1e-4, atol=1e-6)
    assert aim.fitted["tasks"] == [["up", 0.4], ["up", 0.6], ["over", 0.4], ["over", 0.6]]
    assert len(aim.fitted["miss_m_per_round"]) == 8
    first = [-0.05 * d + 0.015 * scene.TASK_TYPES.index(k) for k, d in aim.fitted["tasks"]]
    np.testing.assert_allclose(aim.fitted["miss_m_per_round"][0], first, rtol=1e-5, atol=1e-7)
    monkeypatch.setattr(mjx_eval, "episode_ends", plant(0.8, nonfinite=1.0))
    with pytest.raises(A.AimError, match="diverged"):
        AF.fit(ShownTarget(), ["up"], [0.5], seeds=2, rounds=1)


def test_cpu_fit_uses_new_seeds_each_round_from_the_first(monkeypatch):
    """--simulator cpu: eval.py's episodes with the shift, seeds first_seed onwards, disjoint
    between rounds; the shifts converge as in MJX."""
    from locust_mjx.evaluate import evaluation

    calls = []

    def run_episode(twin, policy, task, seed, aim_dx=0.0, aim_dy=0.0):
        calls.append((task.kind, seed))
        target = task.distance
        landing = target + 0.9 * aim_dx - 0.04 * task.distance  # gain 0.9, bias -0.04 d
        return SimpleNamespace(metrics=SimpleNamespace(landing_x=landing, target_x=target,
                                                       landing_y=aim_dy, target_y=0.0))

    monkeypatch.setattr(evaluation, "run_episode", run_episode)
    aim = AF.fit(ShownTarget(), ["down"], [0.5, 0.7], seeds=2, rounds=6, seed=1000,
                simulator="cpu")
    np.testing.assert_allclose(aim.offsets["down"],
                               0.04 * np.array([0.5, 0.7]) / 0.9 * (1 - 0.1**6), rtol=1e-9)
    # round r: each task (2) on seeds 1000 + 2r and 1001 + 2r
    assert [seed for _, seed in calls] == [1000 + 2 * r + k for r in range(6) for _ in range(2)
                                           for k in range(2)]
    assert aim.fitted["simulator"] == "cpu" and aim.fitted["seed"] == 1000
    with pytest.raises(ValueError, match="simulator 'gpu'"):
        AF.fit(ShownTarget(), ["down"], [0.5], seeds=2, rounds=1, simulator="gpu")


class Recorder:
    """A stand-in policy: no action, and a record of the target x it was shown."""

    def __init__(self):
        self.net = SimpleNamespace(obs_size=62)
        self.seen = []

    def __call__(self, obs):
        self.seen.append(float(obs[A.TARGET_X]))
        return np.zeros(9, np.float32)


def test_eval_shows_the_moved_target_and_measures_the_real_one():
    from locust_mjx.env.config import EnvConfig
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.evaluate.evaluation import run_episode

    twin = CpuLocustEnv(EnvConfig(episode_seconds=0.05))
    task = FixedTask("over", 0.5)
    plain, moved = Recorder(), Recorder()
    a = run_episode(twin, plain, task, seed=3)
    b = run_episode(twin, moved, task, seed=3, aim_dx=0.04)
    np.testing.assert_allclose(np.array(moved.seen) - np.array(plain.seen), 0.04, atol=1e-6)
    assert b.metrics.target_x == a.metrics.target_x and b.metrics.error_cm == a.metrics.error_cm
    assert b.to_dict()["aim_dx_m"] == 0.04 and a.to_dict()["aim_dx_m"] == 0.0


def test_commands_name_a_bad_aim_file_and_keep_an_existing_one(tmp_path, capsys):
    from locust_mjx.evaluate.cli import EvalConfig, run

    policy = tmp_path / "policy"
    shutil.copytree(ROOT / "results" / "gpu_all" / "policy", policy)
    (policy / A.AIM_NAME).unlink(missing_ok=True)
    assert run(EvalConfig(policy, seeds=1, aim=True)) == 2
    assert "aim.json is missing" in capsys.readouterr().err
    assert run(EvalConfig(policy, seeds=1, aim_file=tmp_path / "cpu_aim.json")) == 2
    assert "cpu_aim.json is missing" in capsys.readouterr().err
    (policy / A.AIM_NAME).write_text(json.dumps({"format": A.FORMAT}))
    assert run(EvalConfig(policy, seeds=1, aim=True)) == 2
    assert "has no 'types' entry" in capsys.readouterr().err
    (policy / A.AIM_NAME).write_text(json.dumps(A.Aim({"up": (0.5,)}, {"up": (0.0,)}).to_json()))
    assert run(EvalConfig(policy, types=("up", "over"), seeds=1, aim=True)) == 2
    assert "not for 'over'" in capsys.readouterr().err
    kept = (policy / A.AIM_NAME).read_text()
    # a run directory: its aim is the one beside its exported policy, as eval.py reads it
    for path in (policy, tmp_path):
        assert AF.main([str(path)]) == 2
        assert f"{policy / A.AIM_NAME} exists" in capsys.readouterr().err
    assert (policy / A.AIM_NAME).read_text() == kept


def test_aim_command_seeds_and_out_file(tmp_path, monkeypatch, capsys):
    """--simulator cpu starts at seed 1000 unless told; --out writes there and nowhere else, and
    an existing file is kept without --overwrite."""
    policy = tmp_path / "policy"
    shutil.copytree(ROOT / "results" / "gpu_all" / "policy", policy)
    (policy / A.AIM_NAME).unlink(missing_ok=True)
    seen = []

    def fit(policy, kinds, distances, seeds, rounds, seed, simulator, across_gain=None, pick="last",
            yaw_rounds=0, yaw_share=None, yaw_after_hold=False):
        seen.append((simulator, seed))
        return A.Aim({"down": (0.5,)}, {"down": (float(len(seen)),)},
                     {"simulator": simulator, "miss_m_per_round": [[0.0]], "tasks": [["down", 0.5]]})

    monkeypatch.setattr(AF, "fit", fit)
    out = tmp_path / "fits" / "cpu.json"
    assert AF.main([str(policy), "--simulator", "cpu", "--out", str(out)]) == 0
    assert AF.main([str(policy), "--simulator", "cpu", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert A.Aim.load(out).offsets["down"] == (1.0,)
    assert AF.main([str(policy), "--simulator", "cpu", "--seed", "7", "--out", str(out),
                   "--overwrite"]) == 0
    assert AF.main([str(policy), "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert AF.main([str(policy)]) == 0
    assert seen == [("cpu", 1000), ("cpu", 7), ("mjx", 0)]
    assert A.Aim.load(out).offsets["down"] == (2.0,)
    assert A.Aim.load(policy / A.AIM_NAME).offsets["down"] == (3.0,)


def test_shift_across_moves_only_the_target_y():
    assert A.TARGET_Y == 32
    obs = np.random.default_rng(1).normal(size=(3, 62)).astype(np.float32)
    for shifted in (A.shift_target(obs, 0.0, -0.02),
                    np.asarray(A.shift_target(jnp.asarray(obs), 0.0, -0.02))):
        diff = shifted - obs
        assert diff[:, 32] == pytest.approx([-0.02] * 3, abs=1e-6)
        assert np.count_nonzero(diff) == 3


def test_sideways_shifts_interpolate_round_trip_and_old_files_load(tmp_path):
    aim = A.Aim({"up": (0.4, 0.6)}, {"up": (0.01, 0.03)}, {"rounds": 2}, {"up": (-0.02, -0.04)})
    assert aim.shift(FixedTask("up", 0.5)) == pytest.approx((0.02, -0.03))
    assert aim.shift(FixedTask("up", 0.9)) == pytest.approx((0.03, -0.04))
    assert A.Aim({"up": (0.5,)}, {"up": (0.01,)}).shift(FixedTask("up", 0.5)) == (0.01, 0.0)
    path = tmp_path / "aim.json"
    path.write_text(json.dumps(aim.to_json()))
    assert A.Aim.load(path) == aim
    assert aim.to_json()["format"] == "locust-mjx-aim/4"
    # a file of the third format (the yaw read at the reset) keeps its gain, read at the reset
    third = {**aim.to_json(), "format": "locust-mjx-aim/3", "yaw_gain": -0.5,
             "yaw_after_hold": True}
    path.write_text(json.dumps(third))
    assert (A.Aim.load(path).yaw_gain, A.Aim.load(path).yaw_after_hold) == (-0.5, False)
    after = A.Aim({"up": (0.5,)}, {"up": (0.0,)}, {}, {}, -0.5, yaw_after_hold=True)
    path.write_text(json.dumps(after.to_json()))
    assert A.Aim.load(path) == after
    # a file of the first format (along x only) still loads, with no sideways shift
    old = {"format": "locust-mjx-aim/1", "fitted": {},
           "types": {"up": {"distance_m": [0.5], "offset_m": [0.01]}}}
    path.write_text(json.dumps(old))
    assert A.Aim.load(path).shift(FixedTask("up", 0.5)) == (0.01, 0.0)
    old["types"]["up"]["across_m"] = [0.02]  # not part of the first format: ignored
    path.write_text(json.dumps(old))
    assert A.Aim.load(path).shift(FixedTask("up", 0.5)) == (0.01, 0.0)
    with pytest.raises(A.AimError, match="must name the same task types"):
        A.Aim({"up": (0.5,), "over": (0.5,)}, {"up": (0.0,), "over": (0.0,)}, {}, {"up": (0.0,)})
    with pytest.raises(A.AimError, match="2 distances and 1 sideways shifts"):
        A.Aim({"up": (0.4, 0.6)}, {"up": (0.0, 0.0)}, {}, {"up": (0.0,)})
    with pytest.raises(A.AimError, match="sideways shift that is not finite"):
        A.Aim({"up": (0.5,)}, {"up": (0.0,)}, {}, {"up": (float("nan"),)})


def test_fixed_point_with_a_gain_per_axis():
    """Miss = g * shift + b per axis: with the update divided by g, one round removes it; divided
    by 0.6 g, each round overshoots (by 2/3 of the miss) and it still converges."""
    g, b = np.array([1.0, 0.4]), np.array([[-0.02, 0.01]])
    shift, misses, _ = AF.fixed_point(lambda s: g * s + b, np.zeros((1, 2)), rounds=2, gain=g)
    np.testing.assert_allclose(shift, -b / g)
    np.testing.assert_allclose(misses[1], 0.0, atol=1e-12)
    shift, _, _ = AF.fixed_point(lambda s: g * s + b, np.zeros((1, 2)), rounds=25, gain=g * 0.6)
    np.testing.assert_allclose(shift, -b / g, rtol=1e-3)
    with pytest.raises(ValueError, match="one per axis"):
        AF.fixed_point(lambda s: s, np.zeros(2), rounds=1, gain=g)


class ShownTargetXY(ShownTarget):
    """A stand-in policy whose first two actions are the target x and y it is shown."""

    def apply(self, params, obs):
        return jnp.zeros(9).at[0].set(obs[A.TARGET_X]).at[1].set(obs[A.TARGET_Y])


def test_mjx_fit_across_reaches_each_tasks_sideways_fixed_point(monkeypatch):
    """The landing follows 0.8 of the shown x and 0.3 of the shown y, with biases known per
    task; the fit, told the sideways gain, converges to -bias / gain on both axes."""
    from locust_mjx.evaluate import mjx as mjx_eval

    def episode_ends(env, act, tasks, key, episode_length):
        shown = act(jnp.zeros((tasks.kind.shape[0], 62)))
        return {"overshoot": 0.8 * shown[:, 0] - 0.05 * tasks.distance,
                "across": 0.3 * shown[:, 1] + 0.01 + 0.01 * tasks.distance,
                "nonfinite": jnp.zeros(tasks.kind.shape)}

    monkeypatch.setattr(mjx_eval, "episode_ends", episode_ends)
    aim = AF.fit(ShownTargetXY(), ["down"], [0.4, 0.7], seeds=2, rounds=10, across_gain=0.3)
    d = np.array([0.4, 0.7])
    np.testing.assert_allclose(aim.offsets["down"], 0.05 * d / 0.8 * (1 - 0.2**10), rtol=1e-4)
    np.testing.assert_allclose(aim.across["down"], -(0.01 + 0.01 * d) / 0.3, rtol=1e-4)
    assert aim.fitted["across_gain"] == 0.3 and len(aim.fitted["across_miss_m_per_round"]) == 10
    np.testing.assert_allclose(aim.fitted["miss_m_per_round"][0], -0.05 * d, rtol=1e-5)
    np.testing.assert_allclose(aim.fitted["across_miss_m_per_round"][0], 0.01 + 0.01 * d, rtol=1e-5)
    with pytest.raises(ValueError, match="across_gain = 1.5 must be in"):
        AF.fit(ShownTargetXY(), ["down"], [0.4], seeds=2, rounds=1, across_gain=1.5)


def test_cpu_fit_across_passes_both_shifts_to_eval_episodes(monkeypatch):
    from locust_mjx.evaluate import evaluation

    def run_episode(twin, policy, task, seed, aim_dx=0.0, aim_dy=0.0):
        return SimpleNamespace(metrics=SimpleNamespace(
            landing_x=task.distance + aim_dx - 0.03, target_x=task.distance,
            landing_y=0.5 * aim_dy + 0.012, target_y=0.0))

    monkeypatch.setattr(evaluation, "run_episode", run_episode)
    aim = AF.fit(ShownTarget(), ["over"], [0.5], seeds=2, rounds=3, seed=1000, simulator="cpu",
                across_gain=0.5)
    assert aim.shift(FixedTask("over", 0.5)) == pytest.approx((0.03, -0.024))
    assert aim.fitted["miss_m_per_round"][0] == pytest.approx([-0.03])


def test_eval_shows_the_target_moved_across_and_records_it():
    from locust_mjx.env.config import EnvConfig
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.evaluate.evaluation import run_episode

    class RecorderY(Recorder):
        def __call__(self, obs):
            self.seen.append(float(obs[A.TARGET_Y]))
            return np.zeros(9, np.float32)

    twin = CpuLocustEnv(EnvConfig(episode_seconds=0.05))
    task = FixedTask("up", 0.5)
    plain, moved = RecorderY(), RecorderY()
    a = run_episode(twin, plain, task, seed=2)
    b = run_episode(twin, moved, task, seed=2, aim_dy=-0.03)
    np.testing.assert_allclose(np.array(moved.seen) - np.array(plain.seen), -0.03, atol=1e-6)
    assert b.metrics.target_y == a.metrics.target_y and b.metrics.error_cm == a.metrics.error_cm
    assert b.to_dict()["aim_dy_m"] == -0.03 and a.to_dict()["aim_dy_m"] == 0.0


def test_fixed_point_can_keep_the_measured_round_that_missed_least():
    """A plant that follows the shown target, but flips (a 10 cm miss) beyond 1.5 cm of shift:
    over-correcting rounds (gain 0.6 for a true 1.0) step past it; ``best`` keeps, per task, a
    shift that was measured, the one whose miss was smallest, by hand:
    round 1 at 0 misses 1 (then -1/0.6); round 2 at -5/3 flips; round 3 at -5/3 + 10/0.6."""
    def plant(s):
        s = np.asarray(s, float)
        return np.where(np.abs(s) < 1.5, s + 1.0, 10.0)

    shift, misses, picked = AF.fixed_point(plant, np.zeros(1), rounds=3, gain=0.6, pick="best")
    np.testing.assert_allclose([m[0] for m in misses], [1.0, 10.0, 10.0])
    assert shift[0] == 0.0 and picked.tolist() == [0]
    last, _, picked_last = AF.fixed_point(plant, np.zeros(1), rounds=3, gain=0.6)
    assert picked_last.tolist() == [3] and abs(last[0]) > 1.5  # extrapolated past the flip
    # two axes: the miss's length decides, per task
    two = lambda s: np.asarray(s, float) + np.array([[0.3, 0.4], [1.0, 0.0]])  # noqa: E731
    shift, misses, picked = AF.fixed_point(two, np.zeros((2, 2)), rounds=2, gain=2.0, pick="best")
    np.testing.assert_allclose(shift, [[-0.15, -0.2], [-0.5, 0.0]])  # round 2's, half the miss
    assert picked.tolist() == [1, 1]
    with pytest.raises(ValueError, match="pick = 'first'"):
        AF.fixed_point(plant, np.zeros(1), rounds=1, pick="first")

