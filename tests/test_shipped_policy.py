"""The shipped GPU policy (results/gpu_fast_c51_s1_h200/policy, `python train.py fast --seed
1` from scratch): eval.py on a fresh clone reproduces its reported evaluation, and the README
and docs/results.md show that table.

The reported evaluation is `eval/report.json`: the current model (every link collides, hits
read at every substep, the up platform's edge at 30 cm), 30 starts per row from the reporting
seeds 10000-10029 (docs/eval.md), no aim. The rows at the accuracy target there are asserted
afresh. The policy shipped before it (results/gpu_hold20_300m/policy-best) keeps its table on
the current model in both documents; its table under the earlier model (`eval/eval.json`,
seeds 0-9) and the earlier policies' stay in each run's results/<run>/README.md as history,
checked against their files.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx.constants import REPORT_SEEDS
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import analysis

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "results" / "gpu_fast_c51_s1_h200"
POLICY = SHIPPED / "policy"  # the run's last policy, the actor's EMA (docs/results.md)
PICKED = SHIPPED / "policy-picked"  # what run.pick ranked first on seeds 3000-3009
REPORT = "report.json"
BEFORE = ROOT / "results" / "gpu_hold20_300m"  # the policy shipped before, and its report
BEFORE_REPORT = "report_contacts.json"
EARLIER = tuple(ROOT / "results" / run for run in ("gpu_hold20_300m", "gpu_hold20_218m",
                                                   "gpu_all_150m", "gpu_all_120m", "gpu_all"))
FIRST = str(REPORT_SEEDS.start)
SUBSET = ["--types", "over", "down", "up", "--distances", "0.4", "0.5", "0.7", "--seeds", "2",
          "--first-seed", FIRST]
# per-episode landing error may move where the CPU's float rounding differs from the machine
# that wrote the file (the jump amplifies tiny differences through the contacts: docs/results.md,
# "Between machines"); on the machine that wrote it, every episode repeats to the last digit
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


def run_eval(*args, policy: Path = POLICY) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "eval.py", str(policy), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, env=user_env())


@pytest.mark.timeout(600)
def test_eval_of_the_shipped_policy_reproduces_its_table(tmp_path):
    out = tmp_path / "eval.json"
    proc = run_eval(*SUBSET, "--json", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    shipped = {episode_key(e): e for e in shipped_eval(REPORT)["episodes"]}
    fresh = json.loads(out.read_text())["episodes"]
    assert len(fresh) == 18
    for ep in fresh:
        ref = shipped[episode_key(ep)]
        assert FixedTask(**ep["task"]) == FixedTask(**ref["task"])
        assert ep["error_cm"] == pytest.approx(ref["error_cm"], abs=ERROR_TOLERANCE_CM), episode_key(ep)
        for flag in ("flipped", "torso_hit", "leg_hit", "diverged"):
            assert ep[flag] == ref[flag], (episode_key(ep), flag)


@pytest.mark.timeout(600)
def test_the_rows_at_the_target_reach_it_afresh(tmp_path):
    """The accuracy target (mean under 3% of the nominal distance, every landing under 3 cm, no
    flip, no hit, none diverged) on the rows where the reported table claims it, each evaluated
    again over its 30 reporting seeds; the fresh summary is judged, not the shipped one."""
    rows = [r for r in shipped_eval(REPORT)["summary"] if analysis.meets_target(r)]
    assert rows
    for kind in sorted({r["type"] for r in rows}):
        distances = [str(r["distance_m"]) for r in rows if r["type"] == kind]
        out = tmp_path / f"{kind}.json"
        proc = run_eval("--types", kind, "--distances", *distances, "--seeds", "30",
                        "--first-seed", FIRST, "--json", str(out))
        assert proc.returncode == 0, proc.stderr[-3000:]
        fresh = json.loads(out.read_text())["summary"]
        assert len(fresh) == len(distances)
        for row in fresh:
            assert row["episodes"] == 30
            assert analysis.meets_target(row), (kind, row["distance_m"], row["mean_error_pct"],
                                                row["max_error_cm"], row["flips"], row["hits"])


def grid_table(run: Path) -> str:
    """The accuracy table of a run's 12-task grid (seeds 0-9, the policy alone)."""
    summary = shipped_eval(run=run)["summary"]
    assert {(r["type"], r["distance_m"]) for r in summary} == {
        (t, d) for t in ("over", "down", "up") for d in (0.4, 0.5, 0.6, 0.7)}
    assert all(r["episodes"] >= 10 for r in summary)
    return analysis.accuracy_table_markdown(summary)


@pytest.mark.parametrize("run, name", ((SHIPPED, REPORT), (BEFORE, BEFORE_REPORT)),
                         ids=("shipped", "before"))
def test_the_docs_show_the_shipped_table_and_the_one_before(run, name):
    report = shipped_eval(name, run)
    assert {e["seed"] for e in report["episodes"]} == set(range(REPORT_SEEDS.start,
                                                               REPORT_SEEDS.start + 30))
    assert report["aim"] is None
    table = analysis.accuracy_table_markdown(report["summary"])
    for doc in ("README.md", "docs/results.md"):
        assert table in (ROOT / doc).read_text(), f"{doc} does not hold {run.name}'s table"


@pytest.mark.parametrize("run", EARLIER, ids=lambda run: run.name)
def test_the_earlier_tables_are_kept_in_the_history(run):
    """Under the model before link contacts: the policy shipped before (gpu_hold20_300m)'s
    seeds 0-9 table and the earlier policies', each in its run's README."""
    readme = run / "README.md"
    assert grid_table(run) in readme.read_text(), f"{readme}: the table of {run.name}/eval/eval.json"


def test_meets_target_by_hand():
    row = {"mean_error_pct": 2.9, "max_error_cm": 2.9, "flips": 0, "hits": 0}
    assert analysis.meets_target(row)
    for change in ({"mean_error_pct": 3.0}, {"max_error_cm": 3.0}, {"flips": 1}, {"hits": 1}):
        assert not analysis.meets_target({**row, **change}), change


@pytest.mark.timeout(600)
def test_pick_ranks_the_shipped_runs_policies_by_what_eval_measures(tmp_path):
    """python -m locust_mjx.run.pick on the shipped run's last and picked policies:
    each row's mean error is what eval.py measures on the same starts, and the ranking is by
    rows at the target, then mean error."""
    out = tmp_path / "pick.json"
    args = ["--types", "over", "up", "--distances", "0.7", "--seeds", "2", "--first-seed", "0"]
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.run.pick", str(POLICY),
                           str(PICKED), *args, "--json", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, env=user_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranking = json.loads(out.read_text())["ranking"]
    assert {Path(c["path"]).name for c in ranking} == {"policy-picked", "policy"}
    for cand in ranking:
        ref = tmp_path / f"{Path(cand['path']).name}.json"
        proc = subprocess.run([sys.executable, "eval.py", cand["path"], *args, "--json", str(ref)],
                              cwd=ROOT, capture_output=True, text=True, timeout=600,
                              env=user_env())
        assert proc.returncode == 0, proc.stderr[-3000:]
        measured = {r["type"]: r["mean_error_cm"] for r in json.loads(ref.read_text())["summary"]}
        for row in cand["rows"]:
            assert row["mean_error_cm"] == pytest.approx(measured[row["type"]], abs=1e-9)
    keys = [(c["rows_at_target"], -c["mean_error_cm"]) for c in ranking]
    assert keys == sorted(keys, reverse=True)


def test_the_docs_give_the_shipped_policys_shift_between_builds():
    """eval/between_builds.json (tools/results_figures.py episode-shift of the report against
    the same command under XLA_FLAGS=--xla_cpu_max_isa=SSE4_2), as docs/results.md states it."""
    shift = shipped_eval("between_builds.json")
    assert shift["episodes"] == 360 and shift["rows_at_target_changed"] == 0
    text = " ".join((ROOT / "docs" / "results.md").read_text().split())
    assert (f"moves by {shift['median_cm']:.3f} cm at the median, {shift['p90_cm']:.2f} cm at the "
            f"90th percentile and {shift['max_cm']:.2f} cm at most, {shift['success_changed']} "
            f"episodes of 360 change their success verdict") in text
    assert f"the rows' means move by {shift['row_mean_max_cm']:.2f} cm at most" in text
