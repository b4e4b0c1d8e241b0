"""The walking-against-jumping energy command (locust_mjx.evaluate.energy, docs/walking.md): its
rows and saving against a hand computation on crafted episodes, the not-meaningful marking, its
one-line errors, and one real run through the command."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx.evaluate import energy as E

ROOT = Path(__file__).resolve().parents[1]
JUMP = ROOT / "results" / "gpu_hold20_300m" / "policy-best"
WALK = ROOT / "results" / "cpu_walk"
T2 = 4.302653  # Student t, 97.5%, 2 degrees of freedom: three episodes a row


def rec(policy, energy, travelled, reached=True, flipped=False, task=None, distance=0.5, seed=0):
    return E.EnergyRecord(policy, task or ("over" if policy == "jump" else "flat"), distance, seed,
                          energy, travelled, reached, flipped)


def crafted(walk_travelled=(0.5, 0.5, 0.46), walk_flipped=(False, False, False)):
    jump = [rec("jump", e, 0.5, seed=i) for i, e in enumerate((4.0, 5.0, 6.0))]
    walk = [rec("walk", e, t, flipped=f, seed=i)
            for i, (e, t, f) in enumerate(zip((9.0, 10.0, 11.0), walk_travelled, walk_flipped,
                                              strict=True))]
    return jump + walk


def test_rows_by_hand():
    rows = E.summarize_energy(crafted())
    assert [(r["policy"], r["task"]) for r in rows] == [("jump", "over"), ("walk", "flat")]
    jump, walk = rows
    h = T2 * 1.0 / math.sqrt(3)  # sd of (4, 5, 6) and of (9, 10, 11) is 1
    assert jump["episodes"] == 3 and jump["reached"] == 3 and jump["flips"] == 0
    assert jump["energy_j"] == pytest.approx(5.0) and jump["energy_ci95_j"] == pytest.approx(h, 1e-5)
    assert walk["energy_j"] == pytest.approx(10.0) and walk["energy_ci95_j"] == pytest.approx(h, 1e-5)
    # per 10 cm of the nominal 50 cm: energy / 5
    assert walk["energy_per_nominal_10cm_j"] == pytest.approx(2.0)
    assert walk["energy_per_nominal_10cm_ci95_j"] == pytest.approx(h / 5, 1e-5)
    # per 10 cm travelled: 9 / 5, 10 / 5, 11 / 4.6
    per = [1.8, 2.0, 11 / 4.6]
    mean = sum(per) / 3
    sd = math.sqrt(sum((p - mean) ** 2 for p in per) / 2)
    assert walk["energy_per_10cm_j"] == pytest.approx(mean)
    assert walk["energy_per_10cm_ci95_j"] == pytest.approx(T2 * sd / math.sqrt(3), 1e-5)
    assert walk["mean_travelled_m"] == pytest.approx(1.46 / 3)
    assert walk["min_cover"] == pytest.approx(0.92)


def test_saving_by_hand_and_meaningful():
    records = crafted()
    saves = E.savings(E.summarize_energy(records), records, min_cover=0.9)
    assert len(saves) == 1
    s = saves[0]
    h = T2 / math.sqrt(3)
    # 1 - 5 / 10, the interval (5 / 10) * sqrt((h / 5)^2 + (h / 10)^2)
    assert s["saving"] == pytest.approx(0.5)
    assert s["saving_ci95"] == pytest.approx(0.5 * math.hypot(h / 5, h / 10), 1e-5)
    assert s["meaningful"] and s["not_meaningful_because"] == []
    text = E.tables_markdown(E.summarize_energy(records), saves, 0.9)
    assert "| 50 cm | over | 5.00 J | 10.00 J | 50 ± 28% |" in text
    assert "NOT MEANINGFUL" not in text and "did not walk" not in text


def test_ratio_saving_edges():
    assert E.ratio_saving(3.0, 0.0, 4.0, 0.0) == (0.25, 0.0)
    saving, half = E.ratio_saving(3.0, float("nan"), 4.0, 1.0)  # one episode: no interval
    assert saving == 0.25 and math.isnan(half)
    assert all(math.isnan(x) for x in E.ratio_saving(3.0, 1.0, 0.0, 1.0))


def test_a_walker_that_flips_or_falls_short_is_marked_not_meaningful():
    records = crafted(walk_flipped=(True, False, False))
    s = E.savings(E.summarize_energy(records), records, 0.9)[0]
    assert not s["meaningful"]
    assert s["not_meaningful_because"] == ["the walker flipped in 1 of 3 episodes"]
    # saved all the same, so that the reader sees what the numbers were
    assert s["saving"] == pytest.approx(0.5)

    records = crafted(walk_travelled=(0.5, 0.03, 0.02))
    rows = E.summarize_energy(records)
    s = E.savings(rows, records, 0.9)[0]
    assert s["not_meaningful_because"] == [
        "the walker covered under 90% of the distance in 2 of 3 episodes (mean 37%)"]
    text = E.tables_markdown(rows, [s], 0.9)
    assert "NOT MEANINGFUL" in text
    assert "**The walker did not walk the distance**" in text
    assert "- 50 cm, over: not meaningful: the walker covered under 90%" in text


def test_a_jumper_that_flips_is_named_too():
    records = crafted()
    records[0] = rec("jump", 4.0, 0.5, reached=False, flipped=True)
    s = E.savings(E.summarize_energy(records), records, 0.9)[0]
    assert s["not_meaningful_because"] == ["the jumper (over) flipped in 1 of 3 episodes"]
    assert "**Some comparisons are not meaningful**" in E.tables_markdown(
        E.summarize_energy(records), [s], 0.9)


def test_an_episode_that_did_not_move_has_no_energy_per_10cm_travelled():
    records = crafted(walk_travelled=(0.5, 0.5, 0.0))
    walk = E.summarize_energy(records)[1]
    assert walk["energy_per_10cm_j"] == pytest.approx((1.8 + 2.0) / 2)
    assert walk["energy_per_nominal_10cm_j"] == pytest.approx(2.0)


def one_line_error(capsys, **kw):
    assert E.run(E.EnergyConfig(**kw)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("energy: ") and "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.skipif(not (JUMP.is_dir() and WALK.is_dir()), reason="needs the shipped policies")
def test_one_line_errors(capsys, tmp_path):
    err = one_line_error(capsys, jump=tmp_path / "none", walk=WALK)
    assert err.startswith("energy: --jump: ") and "is missing" in err
    err = one_line_error(capsys, jump=JUMP, walk=tmp_path / "none")
    assert err.startswith("energy: --walk: ") and "is missing" in err
    err = one_line_error(capsys, jump=JUMP, walk=JUMP)
    assert err == f"energy: --walk {JUMP} was trained on the 'jump' task, not 'walk'"
    err = one_line_error(capsys, jump=WALK, walk=WALK)
    assert err == f"energy: --jump {WALK} was trained on the 'walk' task, not 'jump'"
    assert "--seeds 0" in one_line_error(capsys, jump=JUMP, walk=WALK, seeds=0)
    assert "outside" in one_line_error(capsys, jump=JUMP, walk=WALK, distances=(3.0,))
    for name in ("json", "md"):
        kept = tmp_path / f"kept.{name}"
        kept.write_text("keep")
        err = one_line_error(capsys, jump=JUMP, walk=WALK, **{name: kept})
        assert err == f"energy: {kept} exists; pass --overwrite to replace it"
        assert kept.read_text() == "keep"


@pytest.mark.skipif(not (JUMP.is_dir() and WALK.is_dir()), reason="needs the shipped policies")
def test_a_real_run_through_the_command(tmp_path):
    out_json, out_md = tmp_path / "e.json", tmp_path / "e.md"
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.energy", "--jump", str(JUMP),
                           "--walk", str(WALK), "--distances", "0.5", "--seeds", "1",
                           "--json", str(out_json), "--md", str(out_md)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out_json.read_text())
    assert data["format"] == E.FORMAT and data["seeds"] == [10000, 10000]
    assert [(r["policy"], r["task"]) for r in data["rows"]] == [
        ("jump", "flat"), ("jump", "over"), ("walk", "flat")]
    assert len(data["episodes"]) == 3 and all(e["energy_j"] > 0 for e in data["episodes"])
    assert {s["jump_task"] for s in data["savings"]} == {"flat", "over"}
    for s in data["savings"]:
        # one episode a row: the saving without an interval (null, not NaN)
        assert s["saving"] == pytest.approx(1 - s["energy_jump_j"] / s["energy_walk_j"])
        assert s["saving_ci95"] is None
    # the shipped walker tumbles: the command must say so rather than report a saving
    assert not any(s["meaningful"] for s in data["savings"])
    assert "did not walk" in out_md.read_text() and "did not walk" in proc.stdout


def test_the_comparison_plot_shows_each_row_and_hatches_what_is_not_meaningful():
    from locust_mjx.evaluate import analysis  # noqa: PLC0415

    def row(policy, d, e, h, flips=0, cover=1.0):
        return {"policy": policy, "task": "flat", "distance_m": d, "episodes": 10, "reached": 5,
                "flips": flips, "diverged": 0, "min_cover": cover,
                "energy_per_nominal_10cm_j": e, "energy_per_nominal_10cm_ci95_j": h}

    report = {"min_cover": 0.9, "rows": [row("jump", 0.5, 1.5, 0.1), row("jump", 0.7, 1.2, 0.1),
                                         row("walk", 0.5, 4.0, 0.2, cover=0.85),
                                         row("walk", 0.7, 3.0, 0.2, flips=1)]}
    fig = analysis.plot_energy_comparison(report)
    bars = sorted(fig.axes[0].patches, key=lambda b: b.get_x())
    assert [round(b.get_height(), 6) for b in bars] == [1.5, 4.0, 1.2, 3.0]
    assert [bool(b.get_hatch()) for b in bars] == [False, True, False, True]


def test_falls_short_agrees_with_the_reasons_on_every_row():
    """The plot hatches a row by ``analysis.falls_short`` (the row alone); the tables name why
    by ``shortfalls`` (the episodes): the two agree on flipped, short and sound rows."""
    from locust_mjx.evaluate.analysis import falls_short

    for records in (crafted(), crafted(walk_flipped=(True, False, False)),
                    crafted(walk_travelled=(0.5, 0.03, 0.02))):
        for row in E.summarize_energy(records):
            assert falls_short(row, 0.9) == bool(E.shortfalls(row, 0.9, records))
