"""The docs' tables of both blocks of reporting starts (seeds 10000-10029 and 10030-10059) of
the `fast` preset's runs: the aim corrections, the critic comparison, the picked policy, the
H100 runs' READMEs and the aims with the start yaw read after the hold, each from the reports."""

import json
from pathlib import Path

import pytest
from test_fast_run import ROOT, block_numbers, report

from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import analysis, spread


def blocks(run: Path, first: str, second: str) -> tuple[dict, dict]:
    """The reports ``first`` and ``second`` of ``run``'s ``eval/`` (names without .json)."""
    return tuple(json.loads((run / "eval" / f"{n}.json").read_text()) for n in (first, second))


def two_block_cells(a: dict, b: dict) -> str:
    """The cells of two blocks of 30 starts a row (reports ``a`` and ``b``): rows at the target
    on each and on both, the pooled grid mean and landings over 3 cm."""
    at, mean, over = block_numbers(a["episodes"] + b["episodes"])
    return (f"{block_numbers(a['episodes'], a['summary'])[0]} / 12 "
            f"| {block_numbers(b['episodes'], b['summary'])[0]} / 12 | {at} / 12 "
            f"| {mean:.2f} cm | {over} / 720 ({100 * over / 720:.1f}%)")


AIMS = (("none", "report", "report_10030"),
        ("`aim_cpu_xy.json`: per task, along and across", "report_aim_cpu_xy",
         "report_aim_cpu_xy_10030"),
        ("`aim_cpu_yaw.json`: the same + start yaw, share 0.75", "report_aim_cpu_yaw",
         "report_aim_cpu_yaw_10030"),
        ("`aim_cpu_yaw25.json`: the same + start yaw, share 0.25", "report_aim_cpu_yaw25",
         "report_aim_cpu_yaw25_10030"))


def aim_table() -> str:
    """docs/results.md's table of the fast policy's aim corrections on both blocks of reporting
    starts, from the reports: rows at the target per block and pooled, the pooled grid mean and
    landings over 3 cm, the start-yaw gain of the aim file and the uncorrected share k of the
    yaw on the 60 starts (evaluate.spread)."""

    run = ROOT / "results" / "gpu_fast_landing_h100"
    yaws = spread.start_yaws(range(10000, 10060))
    lines = ["| aim | rows, seeds 10000-10029 | rows, 10030-10059 | rows, both | grid mean, both "
             "| landings over 3 cm, both | yaw gain | k, both |", "|---" * 8 + "|"]
    for label, first, second in AIMS:
        a, b = blocks(run, first, second)
        assert {e["seed"] for e in b["episodes"]} == set(range(10030, 10060))
        assert (a["aim"] is None) == (b["aim"] is None)
        if a["aim"]:  # the same shifts (block 1 of the first aim was written in format /2)
            assert a["aim"]["types"] == b["aim"]["types"]
            assert a["aim"].get("yaw_gain", 0.0) == b["aim"].get("yaw_gain", 0.0)
        gain = a["aim"].get("yaw_gain", 0.0) if a["aim"] else 0.0
        k = spread.spread(a["episodes"] + b["episodes"], yaws).yaw_gain
        lines.append(f"| {label} | {two_block_cells(a, b)} | {gain:+.2f} | {k:.2f} |")
    return "\n".join(lines)


def test_the_aim_corrections_on_both_blocks_are_what_docs_report():
    assert aim_table() in (ROOT / "docs" / "results.md").read_text()


def critic_table() -> str:
    """docs/results.md's table of the scalar against the categorical critic, seed 0 on an H100,
    seed 1 on an H200 and an H100, seeds 2 and 3 on an H100, the traction term's three seeds
    and the hold toward the start's angles on an H100, on both blocks of reporting starts, with
    and without each run's aim where it has one, from the reports."""
    lines = ["| critic | aim | rows, seeds 10000-10029 | rows, 10030-10059 | rows, both "
             "| grid mean, both | landings over 3 cm, both |", "|---" * 7 + "|"]
    none = (("none", "report", "report_10030"),)
    aimed = none + (("`aim_cpu_xy.json`", "report_aim_cpu_xy", "report_aim_cpu_xy_10030"),)
    for run, critic, aims in (
            ("gpu_fast_landing_h100", "scalar, seed 0, H100 (`gpu_fast_landing_h100`)", aimed),
            ("gpu_fast_c51_h100", "categorical, seed 0, H100 (`gpu_fast_c51_h100`)", aimed),
            ("gpu_fast_long_h200/chunk1", "scalar, seed 1, H200 (`gpu_fast_long_h200/chunk1`)", none),
            ("gpu_fast_c51_s1_h200", "categorical, seed 1, H200 (`gpu_fast_c51_s1_h200`)", aimed),
            ("gpu_fast_c51_s1_h100", "categorical, seed 1, H100 (`gpu_fast_c51_s1_h100`)", aimed),
            ("gpu_fast_c51_trac10_h100",
             "categorical + `traction` 10, seed 1, H100 (`gpu_fast_c51_trac10_h100`)", aimed),
            ("gpu_fast_c51_s2_h100", "categorical, seed 2, H100 (`gpu_fast_c51_s2_h100`)", aimed),
            ("gpu_fast_c51_s2_trac10_h100",
             "categorical + `traction` 10, seed 2, H100 (`gpu_fast_c51_s2_trac10_h100`)", aimed),
            ("gpu_fast_c51_s3_trac10_h100_8min", "categorical + `traction` 10, seed 3, H100, "
             "8.0 minutes (`gpu_fast_c51_s3_trac10_h100_8min`)", aimed),
            ("gpu_fast_c51_s3_h100", "categorical, seed 3, H100 (`gpu_fast_c51_s3_h100`)", aimed),
            ("gpu_fast_c51_s3_holdstart_h100", "categorical + `--env.hold-target start`, seed 3, "
             "H100 (`gpu_fast_c51_s3_holdstart_h100`)", aimed)):
        for aim, first, second in aims:
            a, b = blocks(ROOT / "results" / run, first, second)
            assert {e["seed"] for e in b["episodes"]} == set(range(10030, 10060))
            assert (a["aim"] is None) == (b["aim"] is None) == (aim == "none")
            lines.append(f"| {critic} | {aim} | {two_block_cells(a, b)} |")
    return "\n".join(lines)


def test_the_critic_comparison_is_what_docs_report():
    assert critic_table() in (ROOT / "docs" / "results.md").read_text()


def test_the_preset_runs_picked_policy_is_what_pick_ranked_first_and_its_readme_shows_it():
    run = ROOT / "results" / "gpu_fast_c51_s1_h200"
    ranking = json.loads((run / "eval" / "pick.json").read_text())["ranking"]
    assert ranking[0]["path"] == "RUN/policy-best"
    assert ranking[0]["rows_at_target"] > ranking[1]["rows_at_target"]
    meta = json.loads((run / "policy-picked" / "policy.json").read_text())
    assert meta["selected"]["env_steps"] == 18_636_800
    readme = (run / "README.md").read_text()
    reports = {n: json.loads((run / "eval" / f"{n}.json").read_text()) for n in (
        "report_picked", "report_picked_10030", "report_picked_aim_cpu_xy",
        "report_picked_aim_cpu_xy_10030")}
    for first, second, label in (
            ("report_picked", "report_picked_10030", "`policy-picked/` | none"),
            ("report_picked_aim_cpu_xy", "report_picked_aim_cpu_xy_10030",
             "`policy-picked/` | `aim_cpu_xy_picked.json`")):
        a, b = reports[first], reports[second]
        assert (a["aim"] is None) == (first == "report_picked")
        assert f"| {label} | {two_block_cells(a, b)} |" in readme
    assert analysis.accuracy_table_markdown(reports["report_picked"]["summary"]) in readme


H100_RUNS = ("gpu_fast_c51_s1_h100", "gpu_fast_c51_trac10_h100", "gpu_fast_c51_s2_h100",
             "gpu_fast_c51_s2_trac10_h100", "gpu_fast_c51_s3_trac10_h100_8min",
             "gpu_fast_c51_s3_h100", "gpu_fast_c51_s3_holdstart_h100")


@pytest.mark.parametrize("run", H100_RUNS)
def test_the_h100_preset_and_traction_runs_readmes_show_their_reports(run):
    """The README of each run of the preset and of the traction term on an H100 since seed 1
    shows its first block's table and both blocks' numbers with and without its aim, as the
    files hold them; each run with a curve also its points, the traction run of seed 1 its
    traction table."""
    path = ROOT / "results" / run
    readme = (path / "README.md").read_text()
    assert analysis.accuracy_table_markdown(report(path)["summary"]) in readme
    for aim, first, second in (("none", "report", "report_10030"),
                               ("`aim_cpu_xy.json`", "report_aim_cpu_xy", "report_aim_cpu_xy_10030")):
        a, b = blocks(path, first, second)
        assert (a["aim"] is None) == (b["aim"] is None) == (aim == "none")
        assert f"| {aim} | {two_block_cells(a, b)} |" in readme
    if run == "gpu_fast_c51_trac10_h100":
        assert (path / "traction.md").read_text().strip() in readme
    if (path / "curve").is_dir():
        curve = json.loads((path / "curve" / "curve.json").read_text())
        assert curve["run"] == f"results/{run}"
        for p in curve["points"]:
            assert (f"| {p['wall_s']:.0f} s | {p['env_steps'] / 1e6:.1f} M | "
                    f"{p['rows_at_target']} / 12 | {p['mean_error_cm']:.2f} cm |") in readme


def yaw_after_hold_table() -> str:
    """docs/eval.md's table of the aims with the start yaw read after the hold, beside each
    run's per-task aim, on both blocks of reporting starts, from the reports."""
    lines = ["| policy | aim | rows, seeds 10000-10029 | rows, 10030-10059 | rows, both "
             "| grid mean, both | landings over 3 cm, both |", "|---" * 7 + "|"]
    for run, label in (("gpu_fast_c51_h100", "seed 0, H100 (`gpu_fast_c51_h100`)"),
                       ("gpu_fast_c51_s1_h200", "seed 1, H200 (`gpu_fast_c51_s1_h200`, shipped)")):
        for aim, name in (("`aim_cpu_xy.json`", "aim_cpu_xy"),
                          ("`aim_cpu_yawhold.json`: + the yaw after the hold", "aim_cpu_yawhold")):
            a, b = blocks(ROOT / "results" / run, f"report_{name}", f"report_{name}_10030")
            lines.append(f"| {label} | {aim} | {two_block_cells(a, b)} |")
    return "\n".join(lines)


def test_the_yaw_after_hold_aims_are_what_docs_report():
    from locust_mjx.evaluate.aim import Aim

    for run in ("gpu_fast_c51_h100", "gpu_fast_c51_s1_h200"):
        aim = Aim.load(ROOT / "results" / run / "aim_cpu_yawhold.json")
        assert aim.yaw_after_hold and aim.yaw_gain < 0
        assert aim.cpu_seeds() == range(1000, 1096)  # 6 rounds of 16, none a reporting seed
        # its per-task shifts are the per-task aim's: the same rounds on the same seeds
        assert aim.shift(FixedTask("up", 0.7)) == Aim.load(
            ROOT / "results" / run / "aim_cpu_xy.json").shift(FixedTask("up", 0.7))
    assert yaw_after_hold_table() in (ROOT / "docs" / "eval.md").read_text()
