"""The `fast` preset's from-scratch runs (results/gpu_fast_c51_s1_h200 and
results/gpu_fast_c51_h100, the preset as it is, seeds 1 and 0; results/gpu_fast_landing_h100,
with the scalar critic, results/gpu_fast_h100, also before its landing term,
results/gpu_fast_heading_h100, with the target in the heading frame, and
results/gpu_fast_bearing_h100, with the bearing term): eval.py on a fresh clone reproduces episodes of
each reported table, each README and docs/training.md show that table and its time-to-target
curve as the files hold them, and the preset is the recipe the runs used."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from test_shipped_policy import ERROR_TOLERANCE_CM, episode_key, run_eval

from locust_mjx.constants import REPORT_SEEDS
from locust_mjx.env.config import PhysicsRanges
from locust_mjx.evaluate import analysis, spread
from locust_mjx.evaluate.metrics import at_target
from locust_mjx.run import config as run_config

ROOT = Path(__file__).resolve().parents[1]
RUNS = ("gpu_fast_c51_s1_h200", "gpu_fast_c51_h100", "gpu_fast_landing_h100", "gpu_fast_h100",
        "gpu_fast_heading_h100")


def uncapped(cfg: run_config.TrainConfig) -> run_config.TrainConfig:
    """A preset as every run here used it: MJX solving all of its candidate contacts
    (EnvConfig.max_contacts came after them; their config.json reads as None)."""
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, max_contacts=None))


def as_made(cfg: run_config.TrainConfig) -> run_config.TrainConfig:
    """A preset as these runs used it: a checkpoint every 10 epochs, where the preset now
    writes one only at the end (which changes nothing the run learns), and no contact cap."""
    assert cfg.checkpoint_every == 0
    return dataclasses.replace(uncapped(cfg), checkpoint_every=10)


NOW = uncapped(run_config.PRESETS["fast"][1])  # the runs since seed 3: the preset but the cap
FAST, SCALAR = as_made(NOW), as_made(run_config.FAST_SCALAR)
run_dirs = pytest.mark.parametrize("run", [ROOT / "results" / r for r in RUNS], ids=RUNS)


def saved(run: Path) -> run_config.TrainConfig:
    """The TrainConfig a run's config.json holds, as train.py wrote it."""
    return run_config.saved_config(json.loads((run / "config.json").read_text()))


def report(run: Path) -> dict:
    return json.loads((run / "eval" / "report.json").read_text())


def fresh_eval(policy: Path, tmp_path: Path, *args) -> dict:
    """eval.py on ``policy`` from the reporting seeds on, as a user runs it: its --json."""
    out = tmp_path / "eval.json"
    proc = run_eval(*args, "--first-seed", str(REPORT_SEEDS.start), "--json", str(out),
                    policy=policy)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text())


@pytest.mark.timeout(600)
def test_eval_reproduces_episodes_of_the_report(tmp_path):
    """On the preset's run (each replay costs a compile; the other runs' reports come from the
    same eval.py, and their policies load in tests/test_formats.py)."""
    run = ROOT / "results" / RUNS[0]
    fresh = fresh_eval(run / "policy", tmp_path, "--types", "over", "up", "--distances", "0.5",
                       "--seeds", "2")["episodes"]
    shipped = {episode_key(e): e for e in report(run)["episodes"]}
    assert len(fresh) == 4
    for ep in fresh:
        ref = shipped[episode_key(ep)]
        assert ep["error_cm"] == pytest.approx(ref["error_cm"], abs=ERROR_TOLERANCE_CM), episode_key(ep)
        for flag in ("flipped", "torso_hit", "leg_hit", "diverged"):
            assert ep[flag] == ref[flag], (episode_key(ep), flag)


@run_dirs
def test_the_report_is_the_reporting_grid_at_nominal_physics(run):
    rep = report(run)
    assert {e["seed"] for e in rep["episodes"]} == set(range(REPORT_SEEDS.start,
                                                            REPORT_SEEDS.start + 30))
    assert {(r["type"], r["distance_m"]) for r in rep["summary"]} == {
        (t, d) for t in ("over", "down", "up") for d in (0.4, 0.5, 0.6, 0.7)}
    nominal = dataclasses.asdict(PhysicsRanges())
    assert {k: list(v) for k, v in rep["physics"].items()} == {k: list(v) for k, v in nominal.items()}
    assert rep["aim"] is None and rep["hold_steps"] == 20


@run_dirs
def test_readme_shows_the_report_table_and_the_curve(run):
    readme = (run / "README.md").read_text()
    assert analysis.accuracy_table_markdown(report(run)["summary"]) in readme
    for p in json.loads((run / "curve" / "curve.json").read_text())["points"]:
        line = (f"| {p['wall_s']:.0f} s | {p['env_steps'] / 1e6:.1f} M | {p['rows_at_target']} / 12 "
                f"| {p['mean_error_cm']:.2f} cm |")
        assert line in readme, line
    at_target = sum(analysis.meets_target(r) for r in report(run)["summary"])
    assert f"{at_target} of 12 rows at the target" in readme
    aimed = json.loads((run / "eval" / "report_aim_cpu_xy.json").read_text())
    assert aimed["aim"]["fitted"]["simulator"] == "cpu"
    assert analysis.accuracy_table_markdown(aimed["summary"]) in readme


PRESET_RUNS = {"gpu_fast_c51_s1_h200": ("H200", 1, FAST), "gpu_fast_c51_h100": ("H100", 0, FAST),
               "gpu_fast_c51_s1_h100": ("H100", 1, FAST), "gpu_fast_c51_s2_h100": ("H100", 2, FAST),
               "gpu_fast_c51_s3_h100": ("H100", 3, NOW)}


@pytest.mark.parametrize("run", PRESET_RUNS)
def test_the_categorical_runs_are_the_preset_as_it_is(run):
    card, seed, preset = PRESET_RUNS[run]
    assert dataclasses.replace(saved(ROOT / "results" / run), run_dir=None) == dataclasses.replace(
        preset, seed=seed)
    assert card in (ROOT / "results" / run / "card.txt").read_text()


def test_the_preset_runs_table_is_in_the_readme_and_the_results():
    run = ROOT / "results" / "gpu_fast_c51_s1_h200"
    table = analysis.accuracy_table_markdown(report(run)["summary"])
    for doc in ("README.md", "docs/results.md"):
        assert table in (ROOT / doc).read_text(), doc
    assert "results/gpu_fast_c51_s1_h200/curve/curve.png" in (ROOT / "docs" / "training.md").read_text()


def test_the_landing_run_is_the_preset_with_the_scalar_critic():
    run = ROOT / "results" / "gpu_fast_landing_h100"
    config = saved(run)
    assert dataclasses.replace(config, run_dir=None) == SCALAR
    assert SCALAR == dataclasses.replace(FAST, sac=dataclasses.replace(FAST.sac, distributional=False))
    table = analysis.accuracy_table_markdown(report(run)["summary"])
    assert table in (ROOT / "docs" / "results.md").read_text()
    docs = (ROOT / "docs" / "training.md").read_text()
    assert "results/gpu_fast_landing_h100/curve/curve.png" in docs
    assert "H100" in (run / "card.txt").read_text()


def test_the_earlier_run_used_the_fast_preset_but_its_landing_term_and_docs_name_it():
    run = ROOT / "results" / "gpu_fast_h100"
    config = saved(run)
    fast = SCALAR
    assert (config.env.weights.landing, fast.env.weights.landing) == (0.0, 1.0)
    assert config.env.hold_steps == fast.env.hold_steps == 20
    assert config.loop == fast.loop and config.sac == fast.sac
    assert config.env.physics == fast.env.physics
    docs = (ROOT / "docs" / "training.md").read_text()
    assert "results/gpu_fast_h100/curve/curve.png" in docs
    assert "H100" in (run / "card.txt").read_text()


def test_the_heading_run_is_the_preset_with_the_heading_frame():
    run = ROOT / "results" / "gpu_fast_heading_h100"
    config = saved(run)
    fast = SCALAR
    assert config.env.target_frame == "heading" and fast.env.target_frame == "world"
    heading = dataclasses.replace(fast, env=dataclasses.replace(fast.env, target_frame="heading"))
    assert dataclasses.replace(config, run_dir=None) == heading
    assert "H100" in (run / "card.txt").read_text()


def traction(cfg, **changes):
    """``cfg`` with ``changes`` and the traction term at weight 10."""
    weights = dataclasses.replace(cfg.env.weights, traction=10.0)
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, weights=weights), **changes)


ONE_CHANGE = {  # run: (the recipe it changed, that recipe with the one change it measured)
    "gpu_fast_c51_h100": (SCALAR, dataclasses.replace(SCALAR, sac=dataclasses.replace(
        SCALAR.sac, distributional=True))),
    "gpu_fast_bearing_h100": (SCALAR, dataclasses.replace(SCALAR, env=dataclasses.replace(
        SCALAR.env, weights=dataclasses.replace(SCALAR.env.weights, bearing=1.0)))),
    "gpu_fast_c51_trac10_h100": (dataclasses.replace(FAST, seed=1), traction(FAST, seed=1)),
    "gpu_fast_c51_s2_trac10_h100": (dataclasses.replace(FAST, seed=2), traction(FAST, seed=2)),
    "gpu_fast_c51_s3_trac10_h100_8min": (
        dataclasses.replace(FAST, seed=3, time_limit_min=8.0),
        traction(FAST, seed=3, time_limit_min=8.0)),
    "gpu_fast_c51_s3_holdstart_h100": (dataclasses.replace(NOW, seed=3), dataclasses.replace(
        NOW, seed=3, env=dataclasses.replace(NOW.env, hold_target="start"))),
}


@pytest.mark.parametrize("run", ONE_CHANGE)
def test_a_one_change_run_is_the_preset_with_that_change(run):
    path = ROOT / "results" / run
    base, changed = ONE_CHANGE[run]
    assert dataclasses.replace(saved(path), run_dir=None) == changed != base
    assert "H100" in (path / "card.txt").read_text()
    rep = report(path)
    assert rep.get("hold_target", "home") == changed.env.hold_target  # replayed with its hold
    at, mean, over = block_numbers(rep["episodes"], rep["summary"])
    flips = sum(e["flipped"] for e in rep["episodes"])
    assert training_row(run).endswith(f"| {at} / 12 | {mean:.2f} cm | {over} / 360 | {flips} |")


def training_row(run: str) -> str:
    """docs/training.md's row of ``run`` in its table of what each change did."""
    rows = [line for line in (ROOT / "docs" / "training.md").read_text().splitlines()
            if line.startswith(f"| `{run}` |")]
    assert len(rows) == 1, run
    return rows[0]


def test_the_preset_runs_rows_in_training_docs_are_their_reports():
    for run in PRESET_RUNS:
        rep = report(ROOT / "results" / run)
        at, mean, over = block_numbers(rep["episodes"], rep["summary"])
        flips = sum(e["flipped"] for e in rep["episodes"])
        assert training_row(run).endswith(f"| {at} / 12 | {mean:.2f} cm | {over} / 360 | {flips} |")


def test_the_bearing_runs_readme_shows_its_table_and_its_hop():
    run = ROOT / "results" / "gpu_fast_bearing_h100"
    rep = report(run)
    assert analysis.accuracy_table_markdown(rep["summary"]) in (run / "README.md").read_text()
    assert rep["aim"] is None and {e["seed"] for e in rep["episodes"]} == set(range(10000, 10030))
    # the hop the README describes: one control step off the ground, two steps after the hold
    assert {round(e["takeoff_s"], 3) for e in rep["episodes"]} == {0.22}
    assert {round(e["flight_s"], 3) for e in rep["episodes"]} == {0.01}


def block_numbers(episodes: list[dict], summary: list[dict] | None = None) -> tuple:
    """(rows at the target, grid mean, landings over 3 cm) of a report's episodes; ``summary``
    None: each row judged here from its pooled episodes (several blocks of starts)."""
    if summary is None:
        rows = spread.by_row(episodes).values()
        at = sum(at_target(np.mean([e["error_cm"] for e in eps]) / 100 / eps[0]["task"]["distance"],
                           max(e["error_cm"] for e in eps) / 100,
                           sum(e["flipped"] or e["diverged"] for e in eps),
                           sum(e["obstacle_hit"] for e in eps))
                 for eps in rows)
        means = [np.mean([e["error_cm"] for e in eps]) for eps in rows]
    else:
        at = sum(analysis.meets_target(r) for r in summary)
        means = [r["mean_error_cm"] for r in summary]
    return at, float(np.mean(means)), sum(e["error_cm"] > 3.0 for e in episodes)


def test_the_second_block_of_reporting_starts_is_what_docs_report():
    run = ROOT / "results" / "gpu_fast_landing_h100"
    first, second = report(run), json.loads((run / "eval" / "report_10030.json").read_text())
    assert {e["seed"] for e in second["episodes"]} == set(range(10030, 10060))
    assert second["physics"] == first["physics"] and second["aim"] is None
    docs = (ROOT / "docs" / "results.md").read_text()
    for label, rep in (("seeds 10000-10029 (the table above)", first),
                       ("seeds 10030-10059", second)):
        at, mean, over = block_numbers(rep["episodes"], rep["summary"])
        assert f"| {label} | {at} / 12 " in docs and f"| {mean:.2f} cm | {over} / 360 |" in docs
    pooled = first["episodes"] + second["episodes"]
    at, mean, over = block_numbers(pooled)
    assert (f"| both, 60 starts a row | {at} / 12 " in docs
            and f"| {mean:.2f} cm | {over} / 720 ({100 * over / 720:.1f}%) |" in docs)


NOMINAL = ROOT / "results" / "gpu_fast_nominal_h100"


@pytest.mark.parametrize("seed", (0, 1))
def test_the_nominal_runs_trained_without_randomisation_and_show_their_tables(seed):
    run = NOMINAL / f"seed{seed}"
    config = saved(run)
    assert config.env.physics.is_nominal() and config.env.weights.landing == 0.0
    assert config.seed == seed and config.loop == FAST.loop
    summary = json.loads((run / "report_summary.json").read_text())["summary"]
    assert analysis.accuracy_table_markdown(summary) in (NOMINAL / "README.md").read_text()
    assert analysis.accuracy_table_markdown(summary) == (run / "report.md").read_text().strip()


@pytest.mark.timeout(600)
def test_a_nominal_row_replays_from_its_policy(tmp_path):
    run = NOMINAL / "seed0"
    (row,) = [r for r in json.loads((run / "report_summary.json").read_text())["summary"]
              if (r["type"], r["distance_m"]) == ("over", 0.6)]
    (fresh,) = fresh_eval(run / "policy", tmp_path, "--types", "over", "--distances", "0.6",
                          "--seeds", "30")["summary"]
    assert fresh["mean_error_cm"] == pytest.approx(row["mean_error_cm"], abs=ERROR_TOLERANCE_CM)
    assert fresh["flips"] == row["flips"]


@pytest.mark.timeout(600)
def test_the_picked_policy_replays_its_table(tmp_path):
    run = ROOT / "results" / "gpu_fast_landing_h100"
    picked = json.loads((run / "eval" / "report_picked.json").read_text())
    assert analysis.accuracy_table_markdown(picked["summary"]) in (run / "README.md").read_text()
    meta = json.loads((run / "policy-picked" / "policy.json").read_text())
    assert meta["selected"]["env_steps"] == 16_588_800
    shipped = {episode_key(e): e for e in picked["episodes"]}
    for ep in fresh_eval(run / "policy-picked", tmp_path, "--types", "down", "--distances", "0.4",
                         "--seeds", "2")["episodes"]:
        assert ep["error_cm"] == pytest.approx(shipped[episode_key(ep)]["error_cm"],
                                               abs=ERROR_TOLERANCE_CM)
