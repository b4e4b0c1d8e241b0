"""tools/sim_gap.py's counts of landings over 3 cm: the CPU side is eval.py's own count, the MJX
side the same bound on the MJX episode ends (checked on hand-made ends)."""

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

from locust_mjx.evaluate import evaluation
from locust_mjx.evaluate import mjx as mjx_eval

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("sim_gap", ROOT / "tools" / "sim_gap.py")
sg = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sg)


def test_the_cpu_count_is_eval_pys():
    for name in ("report.json", "report_10030.json"):
        report = json.loads((ROOT / "results" / "gpu_fast_long_h200" / "eval" / name).read_text())
        missed = sum(map(evaluation.episode_missed, report["episodes"]))
        assert missed == report["landings_over"]["missed"] and 0 < missed < len(report["episodes"])


def test_the_mjx_count_takes_a_flip_a_divergence_and_3_cm_or_more():
    out = {"distance": np.array([0.01, 0.0299, 0.03, 0.05, 0.01, np.nan]),
           "flipped": np.array([0, 0, 0, 0, 1, 0]), "nonfinite": np.array([0, 0, 0, 0, 0, 1])}
    assert mjx_eval.landings_over_mask(out).tolist() == [False, False, True, True, True, True]


def test_a_rate_names_its_count_and_wilson_interval():
    # Wilson 95% for 13 / 360: 2.12-6.08% (by hand: centre (k + z^2/2) / (n + z^2), z = 1.96)
    assert sg.rate(13, 360) == "13 / 360 (3.6%, 2.1-6.1%)"


@pytest.mark.parametrize("name", ["gpu_fast_landing_h100", "gpu_fast_long_h200", "gpu_fast_c51_h100",
                                  "gpu_fast_c51_s1_h200"])
def test_a_runs_table_has_eval_pys_cpu_side_and_the_readme_quotes_its_totals(name):
    run = ROOT / "results" / name
    text = (run / "eval" / "sim_gap.md").read_text()
    report = json.loads((run / "eval" / "report.json").read_text())
    by = {}
    for e in report["episodes"]:
        by.setdefault(f"{e['task']['kind']} {100 * e['task']['distance']:.0f} cm", []).append(e)
    rows = [line.split(" | ") for line in text.splitlines()
            if re.match(r"\| \w+ \d+ cm \|", line)]
    assert len(rows) == 12
    for cells in rows:
        eps = by[cells[0].lstrip("| ")]
        over = np.mean([100 * (e["landing_x"] - e["target_x"]) for e in eps])
        assert cells[2].startswith(f"{over:+.2f} ")
        assert cells[8] == str(sum(map(evaluation.episode_missed, eps)))
    mjx = sum(int(cells[7]) for cells in rows)
    cpu = sum(int(cells[8]) for cells in rows)
    assert f"MJX {sg.rate(mjx, 360)}; CPU MuJoCo {sg.rate(cpu, 360)}" in text
    readme = (run / "README.md").read_text()
    assert f"In MJX {mjx} of 360 landings are over 3 cm ({100 * mjx / 360:.1f}%" in readme
    assert f"against {cpu} ({100 * cpu / 360:.1f}%" in readme
