"""The spread analysis against hand-built reports, the start yaw against the twin's noise, and
its command's one-line refusal."""

import json
import subprocess
import sys

import numpy as np
import pytest

from locust_mjx.env.config import EnvConfig
from locust_mjx.evaluate import spread


def episode(kind, distance, seed, dx_cm, dy_cm):
    return {"task": {"kind": kind, "distance": distance, "height": 0.06, "obstacle_x": 0.2},
            "seed": seed, "target_x": distance, "target_y": 0.0,
            "landing_x": distance + dx_cm / 100, "landing_y": dy_cm / 100}


def test_a_half_corrected_yaw_and_row_biases_by_hand():
    yaws = {0: 0.04, 1: -0.02, 2: 0.01, 3: -0.03}
    along = {0: 0.5, 1: -0.5, 2: 1.0, 3: -1.0}
    eps = []
    for kind, dist, bias in (("over", 0.4, (2.0, 1.0)), ("up", 0.7, (-1.0, -3.0))):
        for s, yaw in yaws.items():  # across: half the yaw's lever, on top of the row's bias
            eps.append(episode(kind, dist, s, bias[0] + along[s], bias[1] + 0.5 * 100 * yaw * dist))
    got = spread.spread(eps, yaws)
    assert got.episodes == 8
    assert got.yaw_gain == pytest.approx(0.5)
    assert got.yaw_corr == pytest.approx(1.0)
    assert got.across_sd_without_yaw_cm == pytest.approx(0.0, abs=1e-9)
    assert got.along_sd_cm == pytest.approx(np.std([0.5, -0.5, 1.0, -1.0]))  # the biases are out
    lever = [0.5 * 100 * y * d for d in (0.4, 0.7) for y in yaws.values()]
    means = [np.mean(lever[:4]), np.mean(lever[4:])]
    centred = [v - means[i // 4] for i, v in enumerate(lever)]
    assert got.across_sd_cm == pytest.approx(np.std(centred))


def test_the_gain_holds_when_the_starts_mean_yaw_is_not_zero():
    """The same starts in every row, their yaws not averaging 0: the row's centring takes the
    mean yaw's share of the miss out with the row's bias, so the lever is centred with it and
    the gain is still the half put in (an uncentred lever finds less)."""
    yaws = {0: 0.04, 1: 0.02, 2: 0.03, 3: -0.01}
    eps = [episode(kind, dist, s, 0.0, bias + 0.5 * 100 * yaw * dist)
           for kind, dist, bias in (("over", 0.4, 1.0), ("up", 0.7, -3.0))
           for s, yaw in yaws.items()]
    got = spread.spread(eps, yaws)
    assert got.yaw_gain == pytest.approx(0.5)
    assert got.across_sd_without_yaw_cm == pytest.approx(0.0, abs=1e-9)
    lever = np.array([100 * y * d for d in (0.4, 0.7) for y in yaws.values()])
    centred = np.concatenate([0.5 * (lever[:4] - lever[:4].mean()),
                              0.5 * (lever[4:] - lever[4:].mean())])
    assert lever @ centred / (lever @ lever) < 0.45  # what the uncentred lever gave


def test_start_yaws_are_the_seeds_noise():
    yaws = spread.start_yaws([3, 4, 3])
    half = EnvConfig().noise.yaw
    assert set(yaws) == {3, 4} and yaws[3] != yaws[4]
    assert all(abs(y) <= half + 1e-6 for y in yaws.values())
    assert spread.start_yaws([4])[4] == yaws[4]


def test_the_command_refuses_a_file_that_is_no_report(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"summary": []}))
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.spread", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "x.json" in proc.stderr


def test_docs_show_the_spread_of_the_shipped_reports():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    names = ["results/gpu_fast_landing_h100/eval/report.json", "results/gpu_fast_h100/eval/report.json",
             "results/gpu_hold20_300m/eval/report_contacts.json"]
    loaded = {n: json.loads((root / n).read_text())["episodes"] for n in names}
    yaws = spread.start_yaws({e["seed"] for eps in loaded.values() for e in eps})
    table = spread.table_markdown({n: spread.spread(eps, yaws) for n, eps in loaded.items()})
    assert table in (root / "docs" / "eval.md").read_text()


def test_touchdown_to_rest_by_hand_leaves_out_a_jump_that_never_touched_down():
    def jump(seed, td_cm, rest_cm, kind="up"):
        ep = episode(kind, 0.4, seed, rest_cm[0], rest_cm[1])
        return ep | {"touchdown_x": 0.4 + td_cm[0] / 100, "touchdown_y": td_cm[1] / 100}

    eps = [jump(0, (1.0, 2.0), (0.5, 0.2)), jump(1, (-1.0, -2.0), (-0.5, -0.2)),
           jump(2, (0.0, 3.0), (0.0, 0.0)) | {"touchdown_y": float("nan")},
           jump(3, (0.0, 0.0), (2.0, 0.0), kind="over")]
    up, over = spread.touchdown_to_rest(eps)
    assert (up.row, up.episodes, over.row, over.episodes) == ("up 40 cm", 2, "over 40 cm", 1)
    assert (up.touchdown_along_sd_cm, up.rest_along_sd_cm) == pytest.approx((1.0, 0.5))
    assert (up.touchdown_across_sd_cm, up.rest_across_sd_cm) == pytest.approx((2.0, 0.2))
    assert over.rest_along_sd_cm == 0.0
    table = spread.rows_markdown([up])
    assert table.splitlines()[-1] == "| up 40 cm | 2 | 1.00 cm | 0.50 cm | 2.00 cm | 0.20 cm |"


def test_the_categorical_critics_readme_shows_its_rows_from_touch_down_to_rest():
    from pathlib import Path

    run = Path(__file__).resolve().parents[1] / "results" / "gpu_fast_c51_h100"
    eps = json.loads((run / "eval" / "report.json").read_text())["episodes"]
    assert spread.rows_markdown(spread.touchdown_to_rest(eps)) in (run / "README.md").read_text()


def test_misses_by_yaw_by_hand():
    yaws = {0: np.radians(0.5), 1: np.radians(-1.5), 2: np.radians(3.5), 3: np.radians(-0.2)}

    def landed(seed, error_cm, flipped=False, diverged=False):
        return episode("over", 0.5, seed, error_cm, 0.0) | {
            "error_cm": error_cm, "flipped": flipped, "diverged": diverged}

    eps = [landed(0, 1.0), landed(0, 3.0), landed(1, 2.9), landed(1, 0.5, flipped=True),
           landed(2, float("nan"), diverged=True), landed(2, 4.0), landed(3, 0.1)]
    bins = spread.misses_by_yaw(eps, yaws)
    # 0-1 deg: seeds 0 and 3, 3 landings, one at 3.0 cm; 1-2: seed 1, the flip; 2-3: none;
    # 3 or more: seed 2, both
    assert [(b.starts, b.landings, b.missed) for b in bins] == [(2, 3, 1), (1, 2, 1), (0, 0, 0),
                                                                (1, 2, 2)]
    table = spread.yaw_markdown(bins).splitlines()
    assert table[2].startswith("| 0-1° | 2 | 3 | 1 | 33.3% (") and table[4] == "| 2-3° | 0 | 0 | 0 | - |"
    assert table[5].startswith("| 3° or more | 1 | 2 | 2 | 100.0% (")
    rho, p, n = spread.yaw_rank_correlation(eps, yaws)
    assert n == 4 and rho > 0


def test_the_hold_turns_the_start():
    held = EnvConfig(hold_steps=20)
    at_reset = spread.start_yaws([10005, 10049], held)
    after = spread.start_yaws([10005, 10049], held, after_hold=True)
    assert spread.start_yaws([10005], EnvConfig(hold_steps=0), after_hold=True)[10005] == at_reset[10005]
    # the settling under the hold PD turns the body by degrees, more than the reset's noise
    assert max(abs(np.degrees(after[s] - at_reset[s])) for s in after) > 1.0


@pytest.mark.timeout(300)
def test_by_yaw_counts_what_eval_counts_and_after_hold_refuses_an_old_report():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "results"
    names = [root / "gpu_fast_c51_s2_h100" / "eval" / n for n in ("report.json", "report_10030.json")]
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.spread", "--by-yaw",
                           "--after-hold", *map(str, names)],
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    counted = sum(json.loads(n.read_text())["landings_over"]["missed"] for n in names)
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| ") and "°" in line]
    assert len(rows) == 4 and sum(int(r.split("|")[4]) for r in rows) == counted
    assert sum(int(r.split("|")[3]) for r in rows) == 720
    old = root / "gpu_fast_landing_h100" / "eval" / "report.json"
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.spread", "--after-hold",
                           str(old)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "replay it again" in proc.stderr


def test_docs_show_the_misses_by_the_yaw_after_the_hold():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    runs = ("gpu_fast_c51_h100", "gpu_fast_c51_s1_h100", "gpu_fast_c51_s2_h100",
            "gpu_fast_c51_trac10_h100", "gpu_fast_c51_s2_trac10_h100",
            "gpu_fast_c51_s3_trac10_h100_8min", "gpu_fast_c51_s1_h200")
    reports = [json.loads((root / "results" / r / "eval" / n).read_text())
               for r in runs for n in ("report.json", "report_10030.json")]
    env = spread.report_env(reports[0])
    assert all(spread.report_env(r) == env for r in reports) and env.hold_steps == 20
    pooled = [e for r in reports for e in r["episodes"]]
    yaws = spread.start_yaws({e["seed"] for e in pooled}, env, after_hold=True)
    docs = (root / "docs" / "eval.md").read_text()
    assert spread.yaw_markdown(spread.misses_by_yaw(pooled, yaws)) in docs
    rho, p, n = spread.yaw_rank_correlation(pooled, yaws)
    assert f"over {n} starts: {rho:.2f} (p = {p:.1g})" in docs


def test_report_env_reads_the_hold_target():
    """A report names the hold it replayed; one written before reports did held toward home."""
    base = {"hold_steps": 20, "noise": {}, "physics": {}}
    assert spread.report_env(base).hold_target == "home"
    assert spread.report_env({**base, "hold_target": "start"}).hold_target == "start"
