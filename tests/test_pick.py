"""locust_mjx.run.pick's ranking and its candidates, on hand-made rows and directories (the replay
itself is checked against the shipped tables in test_shipped_policy.py)."""

from pathlib import Path

import pytest

from locust_mjx.learn.policy import PolicyError
from locust_mjx.run.pick import Candidate, candidates, ranked


def cand(name: str, *rows: tuple[bool, float]) -> Candidate:
    return Candidate(Path(name), [{"at_target": ok, "mean_error_cm": e} for ok, e in rows])


def test_more_rows_at_target_rank_first_then_the_smaller_mean_error():
    a = cand("a", (True, 2.0), (False, 2.0))  # 1 row, 2.0 cm
    b = cand("b", (True, 1.0), (True, 2.9))  # 2 rows, 1.95 cm
    c = cand("c", (True, 0.5), (False, 0.5))  # 1 row, 0.5 cm
    d = cand("d", (True, 2.5), (False, 1.5))  # 1 row, 2.0 cm: ties with a, given after it
    assert [x.path.name for x in ranked([a, b, c, d])] == ["b", "c", "a", "d"]
    assert b.to_dict()["rows_at_target"] == 2 and b.to_dict()["mean_error_cm"] == pytest.approx(1.95)


def touch_policy(path: Path) -> Path:
    path.mkdir(parents=True)
    (path / "policy.json").write_text("{}")
    return path


def test_a_run_directory_offers_its_kept_policies(tmp_path):
    run = tmp_path / "run"
    best, last = touch_policy(run / "policy-best"), touch_policy(run / "policy")
    top = [touch_policy(run / "policy-top" / f"{n:012d}") for n in (4_000_000, 2_000_000)]
    touch_policy(run / "policy-top" / "000006000000.tmp")  # left by a killed run: not a candidate
    assert candidates(run) == [best, last, top[1], top[0]]
    assert candidates(best) == [best]  # an exported policy is its own candidate
    with pytest.raises(PolicyError, match="no exported policy there"):
        candidates(tmp_path / "empty")


def test_bad_input_is_refused_by_name_before_any_replay(tmp_path, capsys):
    from locust_mjx.run.pick import PickConfig, run

    shipped = Path(__file__).resolve().parents[1] / "results" / "gpu_hold20_300m"
    mine = tmp_path / "pick.json"
    mine.write_text("mine")
    assert run(PickConfig((shipped,), json=mine)) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err and mine.read_text() == "mine"
    for bad in ({"seeds": 0}, {"first_seed": -1}):
        assert run(PickConfig((shipped,), **bad)) == 2
        assert "give at least one seed" in capsys.readouterr().err
    assert run(PickConfig((shipped,), types=("sideways",))) == 2
    assert "sideways" in capsys.readouterr().err
    broken = tmp_path / "run" / "policy-top" / "000000000001"
    broken.mkdir(parents=True)
    (broken / "policy.json").write_text("{}")  # its params never written
    assert run(PickConfig((tmp_path / "run",))) == 2
    assert "policy.msgpack is missing" in capsys.readouterr().err


def test_policies_with_the_same_parameters_are_one_candidate(tmp_path):
    from locust_mjx.run.pick import distinct

    paths = []
    for name, params in (("a", b"1"), ("b", b"2"), ("c", b"1")):
        paths.append(tmp_path / name)
        paths[-1].mkdir()
        (paths[-1] / "policy.msgpack").write_bytes(params)
    assert distinct(paths) == {paths[0]: (paths[2],), paths[1]: ()}
