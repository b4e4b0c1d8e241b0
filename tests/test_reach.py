"""The open-loop reach search (locust_mjx.evaluate.reach): its residual and base by hand, and a
tiny search whose best sequence, replayed in a fresh twin, measures what the search saved."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from locust_mjx import constants as C
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import reach

ROOT = Path(__file__).resolve().parents[1]


def test_residual_is_linear_between_knots_and_zero_during_the_hold():
    params = np.zeros((2, C.NUM_ACTUATORS))
    params[1] = 1.0
    params[:, 0] = [0.2, -0.2]
    out = reach.residual(params, (0, 2), steps=5, hold=1)
    # step 0 is the hold; then knot 0 (step 1), halfway (step 2), knot 1 (step 3) and after
    np.testing.assert_allclose(out[:, 1], [0.0, 0.0, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(out[:, 0], [0.0, 0.2, 0.0, -0.2, -0.2])


def test_scripted_base_pushes_for_the_scripted_time_then_tucks():
    from locust_mjx.robot.scripted import JUMP_PUSH_S, JUMP_TUCK

    base = reach.scripted_base(steps=20, hold=3, control_dt=0.01)
    push = round(JUMP_PUSH_S / 0.01)
    femur = base[:, C.HIND_ACTUATOR_ID]
    np.testing.assert_array_equal(femur[:3], 0.0)
    np.testing.assert_array_equal(femur[3:3 + push], 1.0)
    np.testing.assert_array_equal(femur[3 + push:], JUMP_TUCK)
    assert not base[:, list(C.FORE_ACTUATOR_IDS)].any()


def test_score_puts_every_bad_episode_below_every_good_one():
    good = {"travelled_x": 0.01, "error_cm": 60.0, "flipped": False, "torso_hit": False,
            "diverged": False}
    for flag in ("flipped", "torso_hit", "diverged"):
        bad = good | {"travelled_x": 1.5, "error_cm": 0.0, flag: True}
        for objective in ("reach", "target"):
            assert reach.score(bad, objective) < reach.score(good, objective)


def test_tiny_search_saves_a_sequence_that_replays_to_its_measures(tmp_path):
    cfg = reach.ReachConfig(friction=0.5, iterations=1, population=2, elites=1, workers=1,
                            knots=(0, 10), check_frictions=(0.5, 0.9), out=tmp_path / "reach.json")
    assert reach.run(cfg) == 0
    result = json.loads(cfg.out.read_text())
    best = result["best"]
    assert len(result["history"]) == 1
    assert result["history"][0]["best_so_far"] == pytest.approx(best["score"])
    twin = CpuLocustEnv(reach.env_config(cfg, None))
    replay = reach.play(np.array(best["actions"]), twin, FixedTask(kind="flat", distance=0.7),
                        cfg.seed)
    # the saved sequence is the scored one (JSON keeps every float64 digit); a twin that ran
    # other episodes before may differ from a fresh one in the last digits
    assert replay["travelled_x"] == pytest.approx(best["metrics"]["travelled_x"], abs=1e-8)
    assert replay["error_cm"] == pytest.approx(best["metrics"]["error_cm"], abs=1e-6)
    assert reach.score(replay, "reach") == pytest.approx(best["score"], abs=1e-8)
    # the replay at the search's own friction is the best episode again; the table shows the other
    same, other = result["across_friction"]
    assert same["friction"] == 0.5 and same["error_cm"] == pytest.approx(replay["error_cm"])
    row = reach.table_markdown({"tiny": result}).splitlines()[-1]
    assert row.startswith("| tiny | flat 70 cm | 0 | 0.5 | scripted | reach |")
    assert f"0.9: {other['error_cm']:.1f} cm" in row and "0.5:" not in row
    # the study's friction reached every contact of the twin (the model's own is 0.9)
    contacts = twin._nominal.contact_geoms
    np.testing.assert_allclose(twin.model.geom_friction[contacts, 0], 0.5)


def test_cli_refuses_an_existing_out_file_in_one_line(tmp_path):
    out = tmp_path / "mine.json"
    out.write_text("{}")
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.reach", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"reach: {out} exists; give another --out or "
                                                "remove it"]
    assert out.read_text() == "{}"


def test_start_from_refuses_a_file_that_is_not_a_search_of_this_env(tmp_path, capsys):
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"env": {"hold_steps": 7, "episode_steps": 150}}))
    junk = tmp_path / "junk.json"
    junk.write_text("[1, 2]")
    for path, says in ((other, "searched with a hold of 7 and 150 steps, this env has 0"),
                       (junk, "is not a reach search's JSON")):
        assert reach.run(reach.ReachConfig(start_from=path, out=tmp_path / "out.json")) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
        assert not (tmp_path / "out.json").exists()


STUDY = ROOT / "results" / "reach_friction05"
SEARCHES = ("flat70_farthest_f09", "flat70_farthest", "over70", "over70_seed1", "over40", "over50",
            "over60", "up40", "up50", "up50_from_up60", "up60", "up70", "down40", "down50", "down60",
            "down70")  # docs/robustness.md's order: each searched from the one it names


def test_docs_show_the_friction_study_as_its_files_hold_it():
    results = {name: json.loads((STUDY / f"{name}.json").read_text()) for name in SEARCHES}
    assert reach.table_markdown(results) in (ROOT / "docs" / "robustness.md").read_text()
    rows = [r for name, r in results.items() if not name.startswith("flat")]
    assert len({(r["config"]["kind"], r["config"]["distance"]) for r in rows}) == 12
    within = {(r["config"]["kind"], r["config"]["distance"]) for r in rows
              if r["config"]["seed"] == 0 and r["best"]["metrics"]["success"]}
    # docs: 11 of the 12 rows within the target from seed 0's start, up 50 the one missed
    assert len(within) == 11 and ("up", 0.5) not in within
    assert "within the target on 11 of the 12 rows" in (ROOT / "docs" / "robustness.md").read_text()
    for name, r in results.items():
        start_from = r["config"]["start_from"]
        assert start_from is None or Path(start_from).parent == STUDY.relative_to(ROOT), name
        assert r["config"]["policy"] == "results/gpu_fast_c51_s1_h200/policy", name


@pytest.mark.parametrize("name", ("over70", "up40", "down60"))
def test_a_searched_sequence_lands_at_the_target_on_a_floor_of_friction_half(name):
    """Replayed afresh in the CPU twin at friction 0.5, the saved open-loop sequence lands
    where the file says: within 3% of the distance, no flip, no torso hit."""
    from locust_mjx.learn.policy import Policy

    r = json.loads((STUDY / f"{name}.json").read_text())
    c = r["config"]
    cfg = reach.ReachConfig(friction=c["friction"])
    twin = CpuLocustEnv(reach.env_config(cfg, Policy(ROOT / c["policy"])))
    task = FixedTask(kind=c["kind"], distance=c["distance"])
    m = reach.play(np.array(r["best"]["actions"]), twin, task, c["seed"])
    # another machine's float rounding moves a jump's landing a little (ERROR_TOLERANCE_CM)
    assert m["error_cm"] == pytest.approx(r["best"]["metrics"]["error_cm"], abs=0.5)
    assert m["error_cm"] < 3.0 * c["distance"] and m["success"]
    assert not (m["flipped"] or m["torso_hit"] or m["diverged"])


def test_the_policy_base_replays_open_loop_to_the_policys_own_episode():
    """A deterministic policy's actions on a start, played back open loop from the same start,
    give eval.py's episode of that policy (evaluation.run_episode) again."""
    from locust_mjx.evaluate.evaluation import run_episode
    from locust_mjx.learn.policy import Policy

    policy = Policy(ROOT / "results" / "gpu_fast_c51_s1_h200" / "policy")
    cfg = reach.ReachConfig(friction=0.9)
    task = FixedTask(kind="over", distance=0.5)
    twin = CpuLocustEnv(reach.env_config(cfg, policy, nominal=True))
    base = reach.policy_base(twin, policy, task, seed=3)
    assert base.shape == (twin.cfg.episode_steps(), C.NUM_ACTUATORS)
    closed = run_episode(twin, policy, task, 3).metrics
    opened = reach.play(base, twin, task, 3)
    assert opened["error_cm"] == pytest.approx(closed.error_cm, abs=1e-6)
    assert opened["flipped"] == closed.flipped


def test_reach_table_refuses_a_file_that_is_not_a_search_in_one_line(tmp_path):
    junk = tmp_path / "junk.json"
    junk.write_text('{"config": {}}')
    proc = subprocess.run([sys.executable, "tools/results_figures.py", "reach-table", str(junk)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("reach-table: not a reach search's JSON")

