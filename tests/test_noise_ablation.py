"""tools/noise_ablation.py: each noise component alone, the others at 0."""

import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from locust_mjx.env.config import InitNoise
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import evaluation
from locust_mjx.learn.policy import Policy

_spec = importlib.util.spec_from_file_location(
    "noise_ablation", Path(__file__).resolve().parents[1] / "tools" / "noise_ablation.py")
na = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(na)


def test_settings_keep_one_component_each_and_skip_the_ones_already_off():
    noise = dataclasses.replace(InitNoise(), tilt=0.02, yaw=0.0, joint=0.05)
    got = na.settings(noise)
    names = [f.name for f in dataclasses.fields(InitNoise)]
    on = [n for n in names if getattr(noise, n) != 0.0]
    assert list(got) == ["all", "none", *on] and "yaw" not in got
    assert got["all"] == noise
    assert all(getattr(got["none"], n) == 0.0 for n in names)
    for name in on:
        assert {n: getattr(got[name], n) for n in names} == {
            n: (getattr(noise, name) if n == name else 0.0) for n in names}


def test_markdown_orders_by_task_and_signs_the_means():
    row = {"type": "over", "distance_m": 0.7, "mean_error_cm": 2.0, "max_error_cm": 3.0,
           "mean_overshoot_cm": -1.5, "along_sd_cm": 0.5, "lateral_mean_cm": 0.25,
           "lateral_sd_cm": 2.5, "episodes": 10, "missed": 1}
    text = na.markdown([{**row, "noise": "tilt"}, {**row, "distance_m": 0.5, "noise": "all"}])
    lines = text.splitlines()
    assert lines[2].startswith("| over | 50 cm | all |") and lines[3].startswith("| over | 70 cm | tilt |")
    assert "| -1.50 cm | 0.50 cm | +0.25 cm | 2.50 cm | 1 / 10 |" in lines[3]
    assert "| tilt | 1 / 10 | 10.0% (1.8-40.4%) |" in lines  # Wilson 95% of 1 in 10, by table


def test_totals_add_each_settings_rows_in_order():
    rows = [{"noise": "all", "missed": 2, "episodes": 30}, {"noise": "none", "missed": 0, "episodes": 1},
            {"noise": "all", "missed": 1, "episodes": 30}]
    got = na.totals(rows)
    assert [(t["noise"], t["missed"], t["episodes"]) for t in got] == [("all", 3, 60), ("none", 0, 1)]
    assert got[0]["rate_low"] < 3 / 60 < got[0]["rate_high"] and got[1]["rate_low"] == 0.0


def test_the_full_noise_row_is_eval_pys_and_the_noiseless_row_one_episode():
    """On a shipped policy: the 'all' row repeats eval.py's episodes (the same seeds, the
    trained noise, measured afresh on the current model); 'none' has a single episode and no
    spread; every component has a row."""
    run = Path(__file__).resolve().parents[1] / "results" / "gpu_all_150m"
    policy = Policy(run / "policy")
    rows = na.ablation(policy, [FixedTask("over", 0.7)], seeds=2)
    by = {r["noise"]: r for r in rows}
    assert list(by) == list(na.settings(evaluation.env_config_of(policy).noise))
    eps = evaluation.run_grid(policy, [FixedTask("over", 0.7)], 2)
    fresh = [e.metrics.error_cm for e in eps]
    assert by["all"]["episodes"] == 2
    assert by["all"]["mean_error_cm"] == pytest.approx(np.mean(fresh), abs=1e-9)
    assert by["none"]["episodes"] == 1 and by["none"]["lateral_sd_cm"] == 0.0
    assert by["all"]["missed"] == sum(e.metrics.flipped or e.metrics.diverged
                                      or not e.metrics.error_cm < 3.0 for e in eps)


def test_r_squared_by_hand():
    rng = np.random.default_rng(0)
    r, p = rng.uniform(-1, 1, (2, 50))
    linear = np.column_stack([np.ones_like(r), r, p])
    quadratic = np.column_stack([linear, r**2, p**2, r * p])
    assert na.r_squared(linear, 3 * r - 2 * p + 1) == pytest.approx(1.0)
    bowl = r**2 + p**2  # even in both: no line explains it
    assert na.r_squared(linear, bowl) < 0.1
    assert na.r_squared(quadratic, bowl) == pytest.approx(1.0)


def test_tilt_fit_reads_the_tilted_starts_of_eval_pys_episodes():
    """Fitted on 7 tilt-alone starts of the shipped policy: R^2 in [0, 1], a quadratic fit at
    least as good as the linear one it contains, and the spread of the tilt-alone row."""
    policy = Policy(Path(__file__).resolve().parents[1] / "results" / "gpu_all_150m" / "policy")
    task = FixedTask("over", 0.7)
    fit, = na.tilt_fit(policy, [task], seeds=7)
    assert fit["starts"] == 7
    assert 0.0 <= fit["r2_linear"] <= fit["r2_quadratic"] <= 1.0
    base = evaluation.env_config_of(policy)
    tilted = dataclasses.replace(base, noise=na.settings(base.noise)["tilt"])
    tilt_row, = evaluation.summarize(evaluation.run_grid(policy, [task], 7, tilted))
    assert fit["across_sd_cm"] == pytest.approx(tilt_row["lateral_sd_cm"])


def test_the_fast_policys_ablation_repeats_its_reporting_table():
    """The kept ablation of results/gpu_fast_landing_h100 (docs/training.md): its 'all' rows are
    eval.py's report on the same starts, row by row, and its 'all' total is the report's
    episodes over 3 cm, counted here from the episodes themselves."""
    run = Path(__file__).resolve().parents[1] / "results" / "gpu_fast_landing_h100" / "eval"
    ablation = json.loads((run / "noise_ablation.json").read_text())
    report = json.loads((run / "report.json").read_text())
    assert ablation["first_seed"] == 10000 and ablation["seeds"] == 30
    full = [r for r in ablation["rows"] if r["noise"] == "all"]
    key = ("type", "distance_m", "obstacle_x_m", "episodes", "mean_error_cm", "max_error_cm")
    assert [[r[k] for k in key] for r in full] == [[r[k] for k in key] for r in report["summary"]]
    over = sum(e["flipped"] or e["diverged"] or not e["error_cm"] < 3.0 for e in report["episodes"])
    total = {t["noise"]: t for t in ablation["totals"]}
    assert total["all"]["missed"] == over == 13 and total["all"]["episodes"] == 360
    assert sum(t["episodes"] for t in ablation["totals"]) == 360 * (len(total) - 1) + 12
