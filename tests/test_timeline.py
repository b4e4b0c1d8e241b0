"""The run timeline (locust_mjx.run.timeline) against a metrics log worked out by hand."""

import json
from pathlib import Path

import pytest

from locust_mjx.run.timeline import TimelineConfig, read_run, run, table, timeline

ROOT = Path(__file__).resolve().parents[1]


def metrics(walls):
    return [{"epoch": i + 1, "env_steps": 300 + 100 * i, "wall_s": w} for i, w in enumerate(walls)]


def test_timeline_by_hand():
    # epochs of 2, 2, 5 and 2 s: the steady epoch is 2 s, and the third held training up 3 s
    got = timeline(metrics([10.0, 12.0, 14.0, 19.0, 21.0]))
    assert got == {"epochs": 5, "env_steps": 700, "first_epoch_s": 10.0, "steady_epoch_s": 2.0,
                   "steady_env_steps_per_s": 50.0, "held_up_s": 3.0, "longest_epoch_s": 5.0,
                   "last_epoch_s": 21.0}


def test_timeline_needs_two_epochs():
    with pytest.raises(ValueError, match="two epochs"):
        timeline(metrics([10.0]))


def test_cli_table_and_refusals(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "metrics.jsonl").write_text(
        "\n".join(json.dumps(r) for r in metrics([10.0, 12.0, 14.0, 19.0, 21.0])))
    out = tmp_path / "t.json"
    assert run(TimelineConfig(runs=(run_dir,), json=out)) == 0
    assert f"| {run_dir} | 5 | 0.0 M | 10.0 s | 2.00 s | 50 | 3.0 s | 5.0 s | 21.0 s |" in \
        capsys.readouterr().out
    assert json.loads(out.read_text())[0]["held_up_s"] == 3.0
    before = out.read_text()
    assert run(TimelineConfig(runs=(run_dir,), json=out)) == 2  # never replaces a file
    assert out.read_text() == before
    assert run(TimelineConfig(runs=(tmp_path / "nothing",))) == 2
    (run_dir / "metrics.jsonl").write_text('{"epoch": 1}\n{"epoch": 2}\n')
    assert run(TimelineConfig(runs=(run_dir,))) == 2
    err = capsys.readouterr().err
    assert "has no metrics.jsonl" in err and "no 'wall_s' field" in err


def test_training_docs_show_the_h100_runs_timeline():
    """docs/training.md's table of where the H100 runs' wall clock went is the command's."""
    runs = ("gpu_fast_c51_h100", "gpu_fast_c51_s1_h100", "gpu_fast_c51_trac10_h100",
            "gpu_fast_c51_s2_trac10_h100", "gpu_fast_c51_s2_h100", "gpu_fast_c51_s3_h100",
            "gpu_fast_c51_s3_holdstart_h100")
    rows = [{**read_run(ROOT / "results" / r), "run": f"results/{r}"} for r in runs]
    docs = (ROOT / "docs" / "training.md").read_text()
    assert "\n".join("  " + line for line in table(rows).splitlines()) in docs
    before, after = rows[:5], rows[5:]
    assert max(r["held_up_s"] for r in after) < 20 < min(r["held_up_s"] for r in before)
