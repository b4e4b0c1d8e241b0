"""results/gpu_fast_held_h200, the fast preset with ``--loop.store-held-action``: its config is
the preset with that one change, and its README and docs/training.md give the numbers its
metrics log and its report hold."""

import dataclasses
import json
from pathlib import Path

import numpy as np
from test_fast_run import as_made

from locust_mjx.evaluate import analysis
from locust_mjx.run import config as run_config

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "results" / "gpu_fast_held_h200"


def metrics() -> list[dict]:
    return [json.loads(line) for line in (RUN / "metrics.jsonl").read_text().splitlines()]


def at_steps(rows: list[dict], steps: int) -> dict:
    return next(r for r in rows if r["env_steps"] == steps)


def test_the_run_is_the_preset_with_the_held_action_stored():
    saved = run_config.saved_config(json.loads((RUN / "config.json").read_text()))
    fast = as_made(run_config.FAST_SCALAR)  # the preset when it ran, before the categorical critic
    assert saved.loop.store_held_action and not fast.loop.store_held_action
    held = dataclasses.replace(fast, loop=dataclasses.replace(fast.loop, store_held_action=True))
    assert dataclasses.replace(saved, run_dir=None) == held
    assert "H200" in (RUN / "card.txt").read_text()


def test_the_readme_numbers_are_the_metrics_log_and_the_report():
    readme = (RUN / "README.md").read_text()
    rows, ref = metrics(), [json.loads(line) for line in (
        ROOT / "results" / "gpu_fast_landing_h100" / "metrics.jsonl").read_text().splitlines()]
    assert f"{rows[-1]['env_steps'] / 1e6:.1f} M env steps in {rows[-1]['wall_s']:.0f} s" in readme
    for steps, held, preset in ((2_252_800, "17", "5.2"), (5_529_600, "1,195", "12.9"),
                                (18_636_800, "152,000", "29.5")):
        assert round(at_steps(rows, steps)["loss/q"], -3 if steps > 10**7 else 0) == float(
            held.replace(",", "")), steps
        assert f"{at_steps(ref, steps)['loss/q']:.1f}" == preset, steps
        assert held in readme and preset in readme
    assert round(max(r["loss/q"] for r in rows), -3) == 355_000
    assert max(r["loss/q"] for r in ref) < 31
    peak = max(rows, key=lambda r: r["episode/return"])
    assert (peak["env_steps"], round(peak["episode/return"], 1)) == (3_481_600, 17.5)
    flipped = [r["episode/flipped"] for r in rows if r["env_steps"] >= 5_529_600]
    assert f"{np.mean(flipped):.0%} of the training episodes" in readme
    evals = [r["eval/landing_error_cm"] for r in rows if "eval/landing_error_cm" in r]
    assert f"{min(evals):.0f}-{max(evals):.0f} cm" in readme
    assert all(r["eval/tasks_at_target"] == 0 for r in rows if "eval/tasks_at_target" in r)


def test_the_report_table_and_its_counts_are_in_the_readme_and_docs():
    rep = json.loads((RUN / "eval" / "report.json").read_text())
    readme = (RUN / "README.md").read_text()
    assert analysis.accuracy_table_markdown(rep["summary"]) in readme
    episodes = rep["episodes"]
    mean = np.mean([e["error_cm"] for e in episodes])
    flips = sum(e["flipped"] for e in episodes)
    at_target = sum(analysis.meets_target(r) for r in rep["summary"])
    assert (at_target, rep["landings_over"]["missed"], len(episodes)) == (0, 120, 120)
    assert f"grid mean {mean:.1f} cm, all 120 landings over 3 cm, {flips} of them flipped" in readme
    row = (f"| 45.7 M | {at_target} / 12 (10 starts a row) | {mean:.1f} cm | "
           f"{rep['landings_over']['missed']} / 120 | {flips} / 120 |")
    assert row in (ROOT / "docs" / "training.md").read_text()
