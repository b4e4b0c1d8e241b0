"""The aim correction (locust_mjx.aim): where it moves the target, how it interpolates, how its
fixed point converges, and that eval.py shows the policy the moved target but measures the
landing from the real one."""

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx import aim as A
from locust_mjx.tasks import FixedTask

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


def test_fixed_point_on_a_linear_plant():
    """Miss = gain * shift + bias: after k rounds from 0 the shift is -bias / gain times
    (1 - (1 - gain)^k), by hand; it converges for 0 < gain < 2."""
    gain, bias = np.array([0.8, 1.3]), np.array([-0.03, 0.01])
    shift, misses = A.fixed_point(lambda s: gain * s + bias, np.zeros(2), rounds=4)
    np.testing.assert_allclose(shift, -bias / gain * (1 - (1 - gain) ** 4))
    np.testing.assert_allclose(misses[0], bias)
    assert np.all(np.abs(misses[-1]) < np.abs(misses[0]) / 10)


class Recorder:
    """A stand-in policy: no action, and a record of the target x it was shown."""

    def __init__(self):
        self.net = SimpleNamespace(obs_size=62)
        self.seen = []

    def __call__(self, obs):
        self.seen.append(float(obs[A.TARGET_X]))
        return np.zeros(9, np.float32)


def test_eval_shows_the_moved_target_and_measures_the_real_one():
    from locust_mjx.config import EnvConfig
    from locust_mjx.cpu_env import CpuLocustEnv
    from locust_mjx.evaluation import run_episode

    twin = CpuLocustEnv(EnvConfig(episode_seconds=0.05))
    task = FixedTask("over", 0.5)
    plain, moved = Recorder(), Recorder()
    a = run_episode(twin, plain, task, seed=3)
    b = run_episode(twin, moved, task, seed=3, aim_dx=0.04)
    np.testing.assert_allclose(np.array(moved.seen) - np.array(plain.seen), 0.04, atol=1e-6)
    assert b.metrics.target_x == a.metrics.target_x and b.metrics.error_cm == a.metrics.error_cm
    assert b.to_dict()["aim_dx_m"] == 0.04 and a.to_dict()["aim_dx_m"] == 0.0


def test_commands_refuse_a_missing_or_existing_aim_file(tmp_path, capsys):
    from locust_mjx.eval_cli import EvalConfig, run

    policy = tmp_path / "policy"
    shutil.copytree(ROOT / "results" / "gpu_all" / "policy", policy)
    (policy / A.AIM_NAME).unlink(missing_ok=True)
    assert run(EvalConfig(policy, seeds=1, aim=True)) == 2
    assert "aim.json is missing" in capsys.readouterr().err
    (policy / A.AIM_NAME).write_text("{}")
    assert A.main([str(policy)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (policy / A.AIM_NAME).read_text() == "{}"
