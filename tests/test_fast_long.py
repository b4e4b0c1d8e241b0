"""results/gpu_fast_long_h200 (the fast preset's seed 1, and the same run resumed for as long
again): every cell of its README's table is recomputed here from eval.py's reports, episode by
episode, so that the table is what the files give and not numbers typed in."""

import json
import re
from collections import defaultdict
from pathlib import Path

import pytest

from locust_mjx.evaluate.analysis import meets_target
from locust_mjx.evaluate.evaluation import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "results" / "gpu_fast_long_h200"
REPORTS = {  # the README's first column: its two blocks of reporting starts
    "`chunk1/policy`": (RUN / "chunk1" / "eval" / "report.json",
                        RUN / "chunk1" / "eval" / "report_10030.json"),
    "`policy`": (RUN / "eval" / "report.json", RUN / "eval" / "report_10030.json"),
    "`policy-best`": (RUN / "eval" / "report_best.json", RUN / "eval" / "report_best_10030.json"),
    "`gpu_fast_landing_h100/policy` (seed 0, H100)": (
        ROOT / "results" / "gpu_fast_landing_h100" / "eval" / "report.json",
        ROOT / "results" / "gpu_fast_landing_h100" / "eval" / "report_10030.json"),
}


def rows_at_target(episodes: list[dict]) -> int:
    """Rows whose landings all meet the target, from the episodes alone (a hand recount of
    evaluation.summarize's row for meets_target)."""
    by = defaultdict(list)
    for e in episodes:
        by[(e["task"]["kind"], e["task"]["distance"])].append(e)
    count = 0
    for (_, d), eps in by.items():
        err = [e["error_cm"] for e in eps]
        count += meets_target({"mean_error_pct": sum(err) / len(err) / d, "max_error_cm": max(err),
                               "flips": sum(e["flipped"] for e in eps),
                               "diverged": sum(e["diverged"] for e in eps),
                               "hits": sum(e["torso_hit"] or e["leg_hit"] for e in eps)})
    assert len(by) == 12
    return count


def grid_mean(episodes: list[dict]) -> float:
    by = defaultdict(list)
    for e in episodes:
        by[(e["task"]["kind"], e["task"]["distance"])].append(e["error_cm"])
    return sum(sum(v) / len(v) for v in by.values()) / len(by)


def cells(first: Path, second: Path) -> list[str]:
    a, b = (json.loads(p.read_text())["episodes"] for p in (first, second))
    assert {e["seed"] for e in a} == set(range(10000, 10030))
    assert {e["seed"] for e in b} == set(range(10030, 10060))
    both = a + b
    over = sum(e["flipped"] or e["diverged"] or not e["error_cm"] < 3.0 for e in both)
    return [f"{rows_at_target(a)} / 12", f"{rows_at_target(b)} / 12", f"{rows_at_target(both)} / 12",
            f"{grid_mean(both):.2f} cm", f"{over} / {len(both)} ({100 * over / len(both):.1f}%)",
            str(sum(e["flipped"] for e in both))]


@pytest.mark.parametrize("name", list(REPORTS))
def test_each_row_of_the_readme_is_what_its_reports_give(name):
    line = next(r for r in (RUN / "README.md").read_text().splitlines() if r.startswith(f"| {name} |"))
    shown = [c.strip() for c in line.strip("|").split("|")]
    assert shown[2:] == cells(*REPORTS[name])


def test_the_quoted_intervals():
    text = (RUN / "README.md").read_text()
    for k in (24, 28):
        low, high = wilson_interval(k, 720)
        assert f"{100 * low:.1f}-{100 * high:.1f}%" in text


def test_the_curve_is_the_runs_snapshots_and_the_readme_quotes_it():
    """curve.json replays the run's 17 minute snapshots on the first five reporting starts, and
    every "X cm at Y minutes" and "(Z M env steps)" the README says of it is one of its points."""
    curve = json.loads((RUN / "curve" / "curve.json").read_text())
    points = curve["points"]
    assert curve["seeds"] == [10000, 10004] and len(points) == 17
    assert all(len(p["rows"]) == 12 and all(r["episodes"] == 5 for r in p["rows"]) for p in points)
    walls = [p["wall_s"] for p in points]
    assert walls == sorted(walls) and walls[-1] > 17 * 60  # across both chunks
    section = (RUN / "README.md").read_text().split("## Time to target")[1].split("## Files")[0]
    at = {(f"{p['mean_error_cm']:.2f}", f"{p['wall_s'] / 60:.1f}") for p in points}
    quoted = re.findall(r"(\d\.\d\d)(?: cm)? (?:at|by) (\d+\.\d)", section)
    assert len(quoted) >= 5
    for err, minute in quoted:
        assert any(err == e and abs(float(minute) - float(m)) <= 0.05 for e, m in at), (err, minute)
    steps = {round(p["env_steps"] / 1e6, 1) for p in points}
    for m in re.findall(r"\((\d+\.\d) M env steps\)", section):
        assert float(m) in steps, m
    rows = [p["rows_at_target"] for p in points if p["wall_s"] > 580]
    lo, hi = map(int, re.search(r"between (\d+) and (\d+) in the second chunk", section).groups())
    assert (min(rows), max(rows)) == (lo, hi)
