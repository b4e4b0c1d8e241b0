"""The shipped comparison of JCA and JCA* (results/gpu_compare_fast_h100): its final table is
recomputed from the runs' eval.py reports, and the docs show that table, not numbers typed in."""

import json
from pathlib import Path

import pytest

from locust_mjx.evaluate import analysis, comparison

ROOT = Path(__file__).resolve().parents[1]
CMP = ROOT / "results" / "gpu_compare_fast_h100"
NAMES = {"sac": "JCA (`sac`)", "jca-star": "JCA* (`jca-star`)"}


@pytest.fixture(scope="module")
def final():
    return json.loads((CMP / "final.json").read_text())


def test_the_table_is_what_the_reports_give(final):
    runs = comparison.runs_of(CMP)
    assert set(runs) == set(NAMES) and all(len(d) == 3 for d in runs.values())
    for algo, dirs in runs.items():
        rows = [comparison.run_row(json.loads((d / "eval" / "report_10000.json").read_text()))
                for d in dirs]
        line = comparison.learner_row(rows)
        shipped = final["learners"][algo]
        assert line.pop("flips_per_100_ci95") == pytest.approx(shipped["flips_per_100_ci95"])
        assert line == pytest.approx({k: v for k, v in shipped.items()
                                      if k != "flips_per_100_ci95"})
        assert line["jumps"] == 360 and line["rows"] == 12


def test_the_docs_show_that_table(final):
    table = analysis.comparison_table_markdown(final)
    for algo, name in NAMES.items():
        row = next(r for r in table.splitlines() if r.startswith(f"| {algo} |"))
        shown = row.replace(f"| {algo} |", f"| {name} |", 1)
        for doc in ("docs/results.md", "results/gpu_compare_fast_h100/README.md"):
            assert shown in (ROOT / doc).read_text(), (doc, shown)


def test_the_readme_quotes_that_table(final):
    jca, star = final["learners"]["sac"], final["learners"]["jca-star"]
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert (f"{star['grid_mean_cm_mean']:.1f} against {jca['grid_mean_cm_mean']:.1f} cm over the "
            f"grid and {star['flips_per_100']:.1f} against {jca['flips_per_100']:.1f} flips per "
            "100 jumps") in readme
