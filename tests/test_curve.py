"""python -m locust_mjx.run.curve: a run's wall-clock snapshots replayed in CPU MuJoCo."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results" / "gpu_hold20_300m" / "policy-best"


def curve(*args):
    return subprocess.run([sys.executable, "-m", "locust_mjx.run.curve", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def test_each_snapshot_is_a_point_in_time_order(tmp_path):
    run = tmp_path / "run"
    for name in ("00120.0-2000", "00060.5-1000"):
        shutil.copytree(POLICY, run / "policy-time" / name)
    proc = curve(run, "--types", "over", "--distances", "0.5", "--seeds", "1", "--out",
                 tmp_path / "c")
    assert proc.returncode == 0, proc.stderr[-3000:]
    points = json.loads((tmp_path / "c" / "curve.json").read_text())["points"]
    assert [(p["wall_s"], p["env_steps"]) for p in points] == [(60.5, 1000), (120.0, 2000)]
    # the same policy twice: the same episode, measured on the first reporting seed
    assert points[0]["mean_error_cm"] == points[1]["mean_error_cm"]
    assert points[0]["rows"][0]["episodes"] == 1
    assert (tmp_path / "c" / "curve.png").stat().st_size > 10_000


def test_a_run_without_snapshots_is_named(tmp_path):
    proc = curve(tmp_path, "--out", tmp_path / "c")
    assert proc.returncode == 2 and "--snapshot-every-s" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_several_runs_curves_share_one_figure(tmp_path):
    from locust_mjx.evaluate import analysis  # noqa: PLC0415

    for name, errs in (("a", [10.0, 2.0]), ("b", [8.0, 1.0])):
        (tmp_path / f"{name}.json").write_text(json.dumps({"points": [
            {"wall_s": 60.0 * (i + 1), "env_steps": 1e6 * (i + 1), "rows_at_target": i,
             "mean_error_cm": e} for i, e in enumerate(errs)]}))
    fig = analysis.plot_curves({n: tmp_path / f"{n}.json" for n in ("a", "b")})
    rows_wall, rows_steps, err_wall, err_steps = fig.axes  # row by row
    assert [list(line.get_xdata()) for line in err_wall.lines] == [[1.0, 2.0], [1.0, 2.0]]
    assert [list(line.get_ydata()) for line in err_steps.lines] == [[10.0, 2.0], [8.0, 1.0]]
    assert [list(line.get_ydata()) for line in rows_wall.lines] == [[0, 1], [0, 1]]
    assert [line.get_label() for line in rows_steps.lines] == ["a", "b"]
