"""The shipped GPU policy (results/gpu_hold20_300m/policy-best): eval.py on a fresh clone
reproduces its evaluation, and the README and docs/results.md show that evaluation's table.

The accuracy target of issue 6 (mean under 3% of the distance, max under 3 cm, no flips, no
torso hits) is asserted, on fresh episodes, for the rows where the shipped table meets it: 10
of its 12 alone, 11 with the aim along x and across (see docs/results.md). The whole grid does
not reach it yet. The fresh episodes are the table's own seeds: on a CPU whose float rounding
differs from the one that wrote the table, they may move by more than some rows' margins (down
40 cm: 2.97% against 3%), which would then say that those rows are not robustly at the target.
The earlier policies (results/gpu_hold20_218m, results/gpu_all_150m, results/gpu_all_120m,
results/gpu_all) stay documented in docs/results.md; their tables are checked against their
files.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx import analysis
from locust_mjx.tasks import FixedTask

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "results" / "gpu_hold20_300m"
POLICY = SHIPPED / "policy-best"  # the run's best-evaluated policy (docs/results.md)
EARLIER = tuple(ROOT / "results" / run for run in ("gpu_hold20_218m", "gpu_all_150m",
                                                   "gpu_all_120m", "gpu_all"))
SUBSET = ["--types", "over", "down", "up", "--distances", "0.4", "0.5", "0.7", "--seeds", "2"]
# per-episode landing error may move a little where the CPU's float rounding differs from the
# machine that wrote eval.json (the jump amplifies tiny differences through the contacts); on
# the machine that wrote it, every episode repeats to the last digit
ERROR_TOLERANCE_CM = 0.5


def user_env() -> dict:
    """The environment without conftest's --xla_backend_optimization_level=0: eval.py runs as a
    user runs it, since XLA's optimisations change the float rounding of the JAX parts (the
    reset, the policy), and a jump can amplify that past the tolerance."""
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split()
             if not f.startswith("--xla_backend_optimization_level")]
    return {**os.environ, "XLA_FLAGS": " ".join(flags)}


def shipped_eval(name: str = "eval.json", run: Path = SHIPPED) -> dict:
    return json.loads((run / "eval" / name).read_text())


def episode_key(ep: dict) -> tuple:
    return ep["task"]["kind"], round(ep["task"]["distance"], 3), ep["seed"]


AIMS = {"policy": ([], "eval.json"),
        "with-cpu-aim-across": (["--aim-file", str(SHIPPED / "aim_cpu_xy.json")],
                                "eval_aim_cpu_xy.json")}


@pytest.mark.timeout(600)
@pytest.mark.parametrize("aim", AIMS)
def test_eval_of_the_shipped_policy_reproduces_its_table(tmp_path, aim):
    """The policy alone, and with its aim along x and across fitted in CPU MuJoCo (aim_cpu_xy.json)."""
    args, name = AIMS[aim]
    out = tmp_path / "eval.json"
    proc = subprocess.run([sys.executable, "eval.py", str(POLICY), *SUBSET,
                           "--json", str(out), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600, env=user_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    reference = shipped_eval(name)
    assert (reference["aim"] is not None) is bool(args)
    shipped = {episode_key(e): e for e in reference["episodes"]}
    fresh = json.loads(out.read_text())["episodes"]
    assert len(fresh) == 18
    for ep in fresh:
        ref = shipped[episode_key(ep)]
        # as tasks: a field added since the file was written takes its default
        assert FixedTask(**ep["task"]) == FixedTask(**ref["task"])
        assert ep["aim_dx_m"] == pytest.approx(ref["aim_dx_m"])
        assert ep["aim_dy_m"] == pytest.approx(ref.get("aim_dy_m", 0.0))
        assert ep["error_cm"] == pytest.approx(ref["error_cm"], abs=ERROR_TOLERANCE_CM), episode_key(ep)
        assert (ep["flipped"], ep["obstacle_hit"]) == (ref["flipped"], ref["obstacle_hit"])


# (aim arguments, shipped eval file, rows at the target when this was written)
AT_TARGET = {"policy": ([], "eval.json", 10),  # all but down 70 cm and over 40 cm
             # all but down 70 cm (one 3.14 cm landing)
             "with-cpu-aim-across": (AIMS["with-cpu-aim-across"][0], "eval_aim_cpu_xy.json", 11)}


@pytest.mark.timeout(600)
@pytest.mark.parametrize("aim", AT_TARGET)
def test_the_rows_at_the_target_reach_it_afresh(tmp_path, aim):
    """Issue 6's accuracy (mean under 3% of the distance, every landing under 3 cm, no flips, no
    torso hits) on the part of the grid where the shipped table claims it, for the policy alone
    and with the aim along x and across: each such row is evaluated again over its 10 seeds, and
    the fresh summary is judged, not the shipped one."""
    args, name, count = AT_TARGET[aim]
    rows = [r for r in shipped_eval(name)["summary"] if analysis.meets_target(r)]
    assert len(rows) >= count
    for kind in sorted({r["type"] for r in rows}):
        distances = [str(r["distance_m"]) for r in rows if r["type"] == kind]
        out = tmp_path / f"{kind}.json"
        proc = subprocess.run([sys.executable, "eval.py", str(POLICY), "--types", kind,
                               "--distances", *distances, "--seeds", "10", "--json", str(out),
                               *args],
                              cwd=ROOT, capture_output=True, text=True, timeout=600, env=user_env())
        assert proc.returncode == 0, proc.stderr[-3000:]
        fresh = json.loads(out.read_text())["summary"]
        assert len(fresh) == len(distances)
        for row in fresh:
            assert row["episodes"] == 10
            assert analysis.meets_target(row), (kind, row["distance_m"], row["mean_error_pct"],
                                                row["max_error_cm"], row["flips"], row["hits"])


def grid_tables(run: Path) -> tuple[str, str]:
    """(accuracy table, miss split policy alone / CPU-fitted aim) of a run's 12-task grid: the
    aim along x and across where the run has one, else the aim along x."""
    summary = shipped_eval(run=run)["summary"]
    assert {(r["type"], r["distance_m"]) for r in summary} == {
        (t, d) for t in ("over", "down", "up") for d in (0.4, 0.5, 0.6, 0.7)}
    assert all(r["episodes"] >= 10 for r in summary)
    if (run / "eval" / "eval_aim_cpu.json").exists():
        aimed = {"CPU-fitted aim": shipped_eval("eval_aim_cpu.json", run)["summary"]}
    else:
        aimed = {"aim along x and across": shipped_eval("eval_aim_cpu_xy.json", run)["summary"]}
    split = analysis.miss_components_markdown({"policy alone": summary, **aimed})
    return analysis.accuracy_table_markdown(summary), split


def test_the_docs_show_the_shipped_table():
    table, split = grid_tables(SHIPPED)
    across = analysis.accuracy_table_markdown(shipped_eval("eval_aim_cpu_xy.json")["summary"])
    for doc in ("README.md", "docs/results.md"):
        text = (ROOT / doc).read_text()
        assert table in text, f"{doc} does not hold the shipped eval table"
        assert across in text, f"{doc} does not hold the table with the aim along x and across"
    assert split in (ROOT / "docs" / "results.md").read_text(), "docs/results.md: the miss split"


@pytest.mark.parametrize("run", EARLIER, ids=lambda run: run.name)
def test_the_earlier_policies_keep_their_tables(run):
    results = (ROOT / "docs" / "results.md").read_text()
    for table in grid_tables(run):
        assert table in results, f"docs/results.md: a table of results/{run.name}"


def test_meets_target_by_hand():
    row = {"mean_error_pct": 2.9, "max_error_cm": 2.9, "flips": 0, "hits": 0}
    assert analysis.meets_target(row)
    for change in ({"mean_error_pct": 3.0}, {"max_error_cm": 3.0}, {"flips": 1}, {"hits": 1}):
        assert not analysis.meets_target({**row, **change}), change


@pytest.mark.timeout(600)
def test_pick_ranks_the_shipped_policy_above_the_runs_last_one(tmp_path):
    """python -m locust_mjx.pick on the shipped run's two policies, on two rows where the stored
    tables part them (the last policy lands 6.29 cm off at over 70 cm, seed 1, and hits the
    platform at up 70 cm, seed 0): each row's mean error is the stored episodes' mean, and the
    best-evaluated policy comes first."""
    out = tmp_path / "pick.json"
    # the worse one first: the ranking, not the order given, puts the best-evaluated one first
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.pick", str(SHIPPED / "policy"),
                           str(POLICY), "--types", "over", "up", "--distances", "0.7", "--seeds",
                           "2", "--first-seed", "0", "--json", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, env=user_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranking = json.loads(out.read_text())["ranking"]
    assert [Path(c["path"]).name for c in ranking] == ["policy-best", "policy"]
    for cand, stored in zip(ranking, ("eval.json", "eval_latest.json"), strict=True):
        episodes = shipped_eval(stored)["episodes"]
        for row in cand["rows"]:
            errors = [e["error_cm"] for e in episodes if e["seed"] < 2
                      and (e["task"]["kind"], e["task"]["distance"]) == (row["type"], 0.7)]
            assert row["mean_error_cm"] == pytest.approx(sum(errors) / 2, abs=ERROR_TOLERANCE_CM)
    assert ranking[0]["rows_at_target"] > ranking[1]["rows_at_target"] == 0
    assert sum(r["hits"] for r in ranking[1]["rows"]) >= 1
