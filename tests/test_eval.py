"""eval.py on the smoke-run policy: its outputs, errors, grids, holds and seed ranges (the
metric computations on hand-made trajectories are tests/test_metrics.py)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from locust_mjx.evaluate import analysis

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def smoke_policy(smoke_run):
    return smoke_run / "policy"


def run_eval(*args):
    return subprocess.run([sys.executable, "eval.py", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)


@pytest.mark.timeout(900)
def test_eval_writes_json_video_plots_and_csv(smoke_policy, tmp_path):
    out = tmp_path / "out"
    proc = run_eval(smoke_policy, "--types", "over", "up", "--seeds", "1", "--json",
                    out / "eval.json", "--video", out / "jump.gif", "--plots", out / "plots",
                    "--csv", out / "csv")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| type | distance |" in proc.stdout and "at target" in proc.stdout
    for path in ("eval.json", "jump.gif", "plots", "csv"):  # it says where each output went
        assert str(out / path) in proc.stdout, path
    report = json.loads((out / "eval.json").read_text())
    assert {r["type"] for r in report["summary"]} == {"over", "up"}
    assert len(report["episodes"]) == 2
    # the line under the table and its numbers in the JSON, counted from the episodes
    over = report["landings_over"]
    missed = sum(e["flipped"] or e["diverged"] or not e["error_cm"] < 3.0 for e in report["episodes"])
    assert (over["missed"], over["episodes"]) == (missed, 2)
    assert f"{missed} of 2 landings over 3 cm or flipped" in proc.stdout
    for key in ("error_cm", "error_pct", "flipped", "obstacle_hit", "torso_hit", "leg_hit",
                "diverged", "touchdown_x", "touchdown_error_cm", "takeoff_s", "flight_s",
                "peak_height", "energy_j", "energy_per_10cm_j", "success"):
        assert key in report["episodes"][0]
    assert (out / "jump.gif").stat().st_size > 10_000
    import imageio.v3 as iio  # noqa: PLC0415
    assert iio.immeta(out / "jump.gif")["duration"] == 30  # 3 control steps a frame: real time
    assert len(list((out / "plots").glob("*.png"))) == 6
    assert len(list((out / "csv").glob("*.csv"))) == 2
    # an existing output is not overwritten without --overwrite
    again = run_eval(smoke_policy, "--seeds", "1", "--json", out / "eval.json")
    assert again.returncode == 2 and "--overwrite" in again.stderr


def test_eval_errors_name_the_problem(smoke_policy, tmp_path):
    missing = run_eval(tmp_path / "nope")
    assert missing.returncode == 2 and "is missing" in missing.stderr
    stride = run_eval(smoke_policy, "--video", tmp_path / "a.gif", "--video-stride", "0")
    assert stride.returncode == 2 and "--video-stride must be at least 1" in stride.stderr
    assert len(stride.stderr.strip().splitlines()) == 1 and not (tmp_path / "a.gif").exists()
    size = run_eval(smoke_policy, "--video", tmp_path / "a.gif", "--video-size", "8", "240")
    assert size.returncode == 2 and "at least 16 pixels" in size.stderr
    big = run_eval(smoke_policy, "--video", tmp_path / "a.gif", "--video-size", "2000", "240")
    assert big.returncode == 2 and "1280 x 720" in big.stderr
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "policy.json").write_text((smoke_policy / "policy.json").read_text())
    (corrupt / "policy.msgpack").write_bytes(b"\x00\x01garbage")
    bad = run_eval(corrupt)
    assert bad.returncode == 2 and "corrupt" in bad.stderr
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    meta = json.loads((smoke_policy / "policy.json").read_text())
    meta["network"]["obs_size"] = 40
    (wrong / "policy.json").write_text(json.dumps(meta))
    (wrong / "policy.msgpack").write_bytes((smoke_policy / "policy.msgpack").read_bytes())
    mismatch = run_eval(wrong)
    assert mismatch.returncode == 2
    unknown = run_eval(smoke_policy, "--types", "sideways")
    assert unknown.returncode == 2 and "sideways" in unknown.stderr


def test_eval_path_loads_no_training_code():
    code = ("import sys, eval, locust_mjx.evaluate.cli, locust_mjx.learn.policy; "
            "training = {'locust_mjx.learn.training', 'locust_mjx.learn.agents', "
            "'locust_mjx.learn.agents.sac', "
            "'locust_mjx.learn.replay', 'locust_mjx.run.run', 'locust_mjx.run.config'}; "
            "bad = sorted(training & set(sys.modules)); "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]


def test_energy_saving_and_posture_tables_by_hand():

    def ep(energy, travelled, roll, flipped):
        return {"energy_j": energy, "travelled_m": travelled, "energy_per_10cm_j":
                energy / (travelled / 0.1), "max_roll_deg": roll, "max_pitch_deg": 10.0,
                "flipped": flipped}

    jump = {"episodes": [ep(2.0, 0.5, 4.0, False), ep(3.0, 0.5, 200.0, True)]}
    walk = {"episodes": [ep(10.0, 0.5, 1.0, False)]}
    rows = analysis.energy_table({"jump": jump, "walk": walk})
    assert rows[0]["energy_j"] == 2.5 and rows[0]["energy_per_10cm_j"] == pytest.approx(0.5)
    assert rows[1]["energy_per_10cm_j"] == pytest.approx(2.0)
    assert analysis.energy_saving_pct(rows[0], rows[1]) == pytest.approx(75.0)  # 1 - 0.5 / 2
    assert analysis.energy_saving_text(rows[0], rows[1]) == (
        "jumping uses 75.0% less energy per 10 cm than walking")
    assert analysis.energy_saving_text(rows[1], rows[0]).startswith("jumping uses 300.0% more")
    (posture,) = analysis.posture_table({"jump": jump})
    assert posture["flips"] == 1 and posture["max_roll_deg_mean"] == 102.0
    assert posture["max_roll_deg_max"] == 200.0


def test_episode_names_keep_every_grid_task_apart():
    from locust_mjx.env.tasks import FixedTask
    from locust_mjx.evaluate.cli import episode_name

    # the default obstacle keeps the names the notebooks open
    assert episode_name(FixedTask("over", 0.5), 0) == "over_d0.50_h0.06_s0"
    assert episode_name(FixedTask("up", 0.4, lateral=-0.02), 3) == "up_d0.40_y-0.02_h0.06_s3"
    wide = FixedTask("over", 0.7, depth=0.2, obstacle_x=0.3)
    assert episode_name(wide, 1) == "over_d0.70_h0.06_depth0.20_ox0.30_s1"
    grid = [FixedTask("over", 0.7, depth=d, obstacle_x=x) for d in (0.06, 0.2) for x in (0.2, 0.3)]
    assert len({episode_name(t, 0) for t in grid}) == 4


def test_eval_keeps_existing_plots_and_csvs(tmp_path, capsys):
    """Refused before any episode runs, and nothing there is touched."""
    from locust_mjx.evaluate.cli import EvalConfig, run

    policy = ROOT / "results" / "gpu_all_120m" / "policy-best"
    csv, plots = tmp_path / "csv", tmp_path / "plots"
    csv.mkdir()
    plots.mkdir()
    (csv / "down_d0.40_h0.06_s1.csv").write_text("mine")
    (plots / "down_d0.40_h0.06_s0_xz.png").write_text("mine too")
    (plots / "down_d0.40_h0.06_s10_xz.png").write_text("another seed's")
    assert run(EvalConfig(policy, types=("down",), distances=(0.4,), seeds=2, csv=csv)) == 2
    assert "down_d0.40_h0.06_s1.csv exists" in capsys.readouterr().err
    assert run(EvalConfig(policy, types=("down",), distances=(0.4,), seeds=1, plots=plots)) == 2
    err = capsys.readouterr().err
    assert "down_d0.40_h0.06_s0_xz.png exists; pass --overwrite" in err
    # tasks closer than the names' centimetres are refused before anything runs or is written
    assert run(EvalConfig(policy, types=("down",), distances=(0.4,), heights=(0.025, 0.03),
                          seeds=1, csv=tmp_path / "fresh")) == 2
    assert "would write the same plot and CSV files (down_d0.40_h0.03_s0)" in capsys.readouterr().err
    assert not (tmp_path / "fresh").exists()
    assert (csv / "down_d0.40_h0.06_s1.csv").read_text() == "mine"
    assert (plots / "down_d0.40_h0.06_s0_xz.png").read_text() == "mine too"


def test_first_seed_runs_the_later_starts_of_a_longer_grid(tmp_path, capsys):
    """--first-seed 2 --seeds 1 is the third episode of --seeds 3, not a new start; no seeds,
    or a negative first one, is refused by name."""
    from locust_mjx.evaluate.cli import EvalConfig, run

    policy = ROOT / "results" / "gpu_all_150m" / "policy"
    grid = {"types": ("down",), "distances": (0.4,)}
    assert run(EvalConfig(policy, **grid, seeds=3, json=tmp_path / "all.json")) == 0
    assert run(EvalConfig(policy, **grid, seeds=1, first_seed=2, json=tmp_path / "late.json")) == 0
    every = json.loads((tmp_path / "all.json").read_text())["episodes"]
    (late,) = json.loads((tmp_path / "late.json").read_text())["episodes"]
    assert [e["seed"] for e in every] == [0, 1, 2] and late["seed"] == 2
    assert late["error_cm"] == every[2]["error_cm"]
    assert late["error_cm"] != every[0]["error_cm"]
    capsys.readouterr()
    for bad in ({"seeds": 0}, {"first_seed": -1}):
        assert run(EvalConfig(policy, **grid, **bad)) == 2
        assert "give at least one seed" in capsys.readouterr().err


def test_an_episodes_torques_are_what_the_motors_got_during_a_hold():
    """With ``hold_steps``, the trajectory's torques are the hold PD's for those steps (from the
    state before each), then the policy's, each times the gear."""
    from types import SimpleNamespace

    from locust_mjx.env.config import EnvConfig
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.env.features import OBS_SIZE
    from locust_mjx.env.tasks import FixedTask
    from locust_mjx.evaluate import evaluation
    from locust_mjx.robot import scripted

    twin = CpuLocustEnv(EnvConfig(hold_steps=2, episode_seconds=0.04))
    fr = twin.frame
    seen = []

    def policy(obs):  # a constant push, recording the state the hold PD sees
        seen.append((twin.data.qpos[fr.act_qadr].copy(), twin.data.qvel[fr.act_dadr].copy()))
        return np.full(9, 0.5)

    policy.net = SimpleNamespace(obs_size=OBS_SIZE)
    ep = evaluation.run_episode(twin, policy, FixedTask("over", 0.5), seed=0)
    torque = ep.trajectory["torque"]
    assert torque.shape == (4, 9)
    for k in range(2):
        np.testing.assert_allclose(torque[k], scripted.hold_action(*seen[k], fr.q_home) * fr.gear)
    np.testing.assert_allclose(torque[2:], np.broadcast_to(0.5 * fr.gear, (2, 9)))


def test_hold_steps_overrides_the_policys_own_hold(tmp_path, capsys):
    """--hold-steps N: for the first N steps the motors get the hold PD whatever the policy, so
    two different policies (trained with no hold and with a 20-step one) give the same first N
    steps to the digit, and part after; a hold as long as the episode is refused by name."""
    from locust_mjx.evaluate.cli import EvalConfig, run

    grid = {"types": ("down",), "distances": (0.4,), "seeds": 1, "hold_steps": 40}
    rows = []
    for name in ("gpu_all_150m/policy", "gpu_hold20_300m/policy-best"):
        out = tmp_path / name.replace("/", "_")
        assert run(EvalConfig(ROOT / "results" / name, **grid, csv=out, json=out / "e.json")) == 0
        saved = json.loads((out / "e.json").read_text())
        assert (saved["hold_steps"], saved["hold_target"]) == (40, "home")
        rows.append(np.loadtxt(out / "down_d0.40_h0.06_s0.csv", delimiter=",", skiprows=1))
    np.testing.assert_array_equal(rows[0][:40], rows[1][:40])
    assert not np.array_equal(rows[0][40:45], rows[1][40:45])
    capsys.readouterr()
    for bad in (150, -1):
        policy = ROOT / "results" / "gpu_all_150m" / "policy"
        assert run(EvalConfig(policy, **{**grid, "hold_steps": bad})) == 2
        assert f"hold_steps = {bad}" in capsys.readouterr().err


def test_aim_and_pick_refuse_the_reporting_seeds(smoke_policy):
    from locust_mjx.constants import REPORT_SEEDS
    from locust_mjx.evaluate import aim_fit as aim
    from locust_mjx.run import pick

    with pytest.raises(ValueError, match="reporting seeds"):
        aim.fit(None, ["over"], [0.5], seeds=4, rounds=2, seed=REPORT_SEEDS.start - 4,
                simulator="cpu")
    code = pick.run(pick.PickConfig(paths=(smoke_policy,), seeds=2,
                                    first_seed=REPORT_SEEDS.stop - 1))
    assert code == 2


def test_a_policy_trained_with_other_start_noise_is_replayed_from_the_reporting_noise(tmp_path):
    """The starts are the evaluation's, not the training's: the same policy with a wider yaw
    noise written into its env config lands where it does with the default noise, and the JSON
    records the noise of the starts (InitNoise's defaults)."""
    import dataclasses
    import shutil

    from locust_mjx.env.config import InitNoise
    from locust_mjx.evaluate.cli import EvalConfig, run

    src = ROOT / "results" / "gpu_all_150m" / "policy"
    wide = shutil.copytree(src, tmp_path / "wide")
    meta = json.loads((wide / "policy.json").read_text())
    assert meta["env"]["noise"] == dataclasses.asdict(InitNoise())
    meta["env"]["noise"] = {**meta["env"]["noise"], "yaw": 0.3, "position": 0.05}
    (wide / "policy.json").write_text(json.dumps(meta))
    grid = {"types": ("over",), "distances": (0.5,), "seeds": 2}
    reports = []
    for path in (src, wide):
        out = tmp_path / f"{path.name}.json"
        assert run(EvalConfig(path, **grid, json=out)) == 0
        reports.append(json.loads(out.read_text()))
    assert reports[1]["noise"] == dataclasses.asdict(InitNoise())
    assert [e["error_cm"] for e in reports[1]["episodes"]] == [
        e["error_cm"] for e in reports[0]["episodes"]]
