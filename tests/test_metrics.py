"""The metric computations of eval.py on hand-made trajectories and summaries: landing point,
stage timings, flips, hits, divergence, energy, the per-row summary and its interval, and the
comparison of two evaluations."""

import math

import numpy as np
import pytest

from locust_mjx.env.features import LANDING, SOARING, TAKEOFF
from locust_mjx.evaluate import analysis
from locust_mjx.evaluate import metrics as M
from locust_mjx.evaluate.evaluation import mean_interval


def hand_trajectory(final_x=0.52, flip=False, hit=False, final_y=0.0):
    """A 1 s jump sampled at 10 ms: take-off at 0.10 s, flight to 0.50 s, then still."""
    t = np.arange(1, 101) * 0.01
    x = np.clip((t - 0.1) / 0.4, 0, 1) * final_x
    z = 0.065 + np.where((t > 0.1) & (t < 0.5), 1.6 * (t - 0.1) * (0.5 - t), 0.0)
    pos = np.stack([x, x / final_x * final_y, z], axis=1)
    rpy = np.zeros((t.size, 3))
    if flip:
        rpy[60:, 1] = np.deg2rad(120)
    i = np.arange(t.size)  # sample i is at t = (i + 1) * 10 ms
    stage = np.where(i < 9, TAKEOFF, np.where(i < 49, SOARING, LANDING))
    energy = np.where(i < 10, 0.05, 0.0)  # 0.5 J in the push
    obstacle = np.zeros_like(t)
    if hit:
        obstacle[30] = 1.0
    return t, pos, rpy, stage, energy, obstacle


def metrics_of(**kw):
    t, pos, rpy, stage, energy, obstacle = hand_trajectory(**kw)
    return M.jump_metrics(t, pos, rpy, stage, energy, obstacle, target=[0.5, 0, 0],
                          start=[0, 0, 0], start_z=0.0)


def test_known_landing_point():
    m = metrics_of()
    assert m.landing_x == pytest.approx(0.52)
    assert m.error_cm == pytest.approx(2.0) and m.error_pct == pytest.approx(4.0)
    assert not m.success  # 4% > 3%
    assert metrics_of(final_x=0.51).success  # 2% < 3%


def test_known_stage_timings_and_height():
    m = metrics_of()
    assert m.takeoff_s == pytest.approx(0.10) and m.touchdown_s == pytest.approx(0.50)
    assert m.flight_s == pytest.approx(0.40)
    assert m.peak_height == pytest.approx(0.065 + 1.6 * 0.2 * 0.2, abs=1e-3)


def test_known_flip_and_hit():
    flipped = metrics_of(flip=True, final_x=0.5)
    assert flipped.flipped and flipped.max_pitch_deg == pytest.approx(120) and not flipped.success
    hit = metrics_of(hit=True, final_x=0.5)
    assert hit.obstacle_hit and not hit.success
    assert not metrics_of().flipped


def test_the_environments_flip_termination_counts_as_a_flip():
    t, pos, rpy, stage, energy, obstacle = hand_trajectory(final_x=0.5)
    rpy[-1, 0] = np.deg2rad(80)  # ended by the env at 80 deg of roll, never past 90
    env_flipped = np.zeros_like(t)
    env_flipped[-1] = 1.0
    m = M.jump_metrics(t, pos, rpy, stage, energy, obstacle, target=[0.5, 0, 0], start=[0, 0, 0],
                       start_z=0.0, env_flipped=env_flipped)
    assert m.flipped and not m.success and m.max_roll_deg == pytest.approx(80)
    assert not M.jump_metrics(t, pos, rpy, stage, energy, obstacle, target=[0.5, 0, 0],
                              start=[0, 0, 0], start_z=0.0, env_flipped=0 * env_flipped).flipped


def test_error_pct_is_of_the_nominal_distance():
    t, pos, rpy, stage, energy, obstacle = hand_trajectory(final_x=0.51)
    # a noisy start 1 cm behind: 1 cm off over the nominal 50 cm is 2%, not 1/51
    m = M.jump_metrics(t, pos, rpy, stage, energy, obstacle, target=[0.5, 0, 0],
                       start=[-0.01, 0, 0], start_z=0.0, distance=0.5)
    assert m.error_pct == pytest.approx(2.0)


def test_touchdown_point_is_the_first_landing_sample():
    m = metrics_of()
    first = int(np.flatnonzero(hand_trajectory()[3] >= LANDING)[0])
    assert m.touchdown_x == pytest.approx(hand_trajectory()[1][first, 0])
    assert m.touchdown_error_cm == pytest.approx(100 * abs(m.touchdown_x - 0.5))


def test_a_diverged_episode_or_a_leg_hit_is_a_failure():
    t, pos, rpy, stage, energy, obstacle = hand_trajectory(final_x=0.5)
    bad = np.zeros_like(t)
    bad[-1] = 1.0
    kw = dict(target=[0.5, 0, 0], start=[0, 0, 0], start_z=0.0)
    assert M.jump_metrics(t, pos, rpy, stage, energy, obstacle, **kw).success
    diverged = M.jump_metrics(t, pos, rpy, stage, energy, obstacle, nonfinite=bad, **kw)
    assert diverged.diverged and not diverged.success
    leg = M.jump_metrics(t, pos, rpy, stage, energy, obstacle, leg_hit=bad, **kw)
    assert leg.leg_hit and leg.obstacle_hit and not leg.torso_hit and not leg.success


def test_mean_interval_is_students_t():
    # 4 values, sd 1.2910 (ddof 1), t(0.975, 3) = 3.1824: half-width 3.1824 * 1.2910 / 2
    assert mean_interval([1.0, 2.0, 3.0, 4.0]) == pytest.approx(3.18245 * 1.290994 / 2, rel=1e-4)
    assert math.isnan(mean_interval([1.0]))


def test_known_energy():
    m = metrics_of()
    assert m.energy_j == pytest.approx(0.5)
    assert m.travelled_m == pytest.approx(0.52)
    assert m.energy_per_10cm_j == pytest.approx(0.5 / 5.2)
    assert math.isnan(M.energy_per_10cm(1.0, 0.0))


def test_summary_keeps_tasks_of_other_heights_apart():
    from locust_mjx.env.tasks import FixedTask
    from locust_mjx.evaluate.evaluation import Episode, summarize

    def episode(height, error_cm, flipped=False):
        m = metrics_of(final_x=0.5 + error_cm / 100, flip=flipped)
        return Episode(FixedTask("up", 0.5, height, 0.06, 0.2), 0, m, {}, None)

    rows = summarize([episode(0.10, 2.0), episode(0.03, -1.0), episode(0.10, 4.0, flipped=True)])
    assert [(r["height_m"], r["episodes"]) for r in rows] == [(0.03, 1), (0.10, 2)]
    low, high = rows
    assert low["mean_error_cm"] == pytest.approx(1.0, abs=1e-6)
    assert low["mean_overshoot_cm"] == pytest.approx(-1.0, abs=1e-5)  # 1 cm short
    assert high["mean_error_cm"] == pytest.approx(3.0, abs=1e-6)
    assert high["max_error_cm"] == pytest.approx(4.0, abs=1e-6)
    assert (low["flips"], high["flips"]) == (0, 1)
    assert high["mean_error_pct"] == pytest.approx(6.0, abs=1e-5)  # 3 cm of 50 cm
    assert high["mean_overshoot_cm"] == pytest.approx(3.0, abs=1e-5)  # both land beyond


def test_landings_over_counts_misses_and_flips_with_the_wilson_interval():
    from locust_mjx.env.tasks import FixedTask
    from locust_mjx.evaluate.evaluation import Episode, grid_line, landings_over, summarize

    def episode(seed, error_cm, flipped=False):
        m = metrics_of(final_x=0.5 + error_cm / 100, flip=flipped)
        return Episode(FixedTask("up", 0.5, 0.06, 0.06, 0.2), seed, m, {}, None)

    # 20 landings: 17 under 3 cm, two over it (3.5 and 3.2 cm), one flip that landed at 1 cm
    eps = ([episode(s, 1.0) for s in range(17)]
           + [episode(17, 3.5), episode(18, 1.0, flipped=True), episode(19, 3.2)])
    over = landings_over(eps)
    assert (over["missed"], over["episodes"]) == (3, 20) and over["rate"] == pytest.approx(0.15)
    # Wilson score interval by hand: z = 1.959964, p = 0.15, n = 20
    z, p, n = 1.959964, 0.15, 20
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert over["rate_low"] == pytest.approx(centre - half, abs=1e-5)
    assert over["rate_high"] == pytest.approx(centre + half, abs=1e-5)
    line = grid_line(summarize(eps), over)
    assert line.startswith("0 of 1 rows at the target; 3 of 20 landings over 3 cm or flipped (15.0%")
    assert f"95% interval {100 * (centre - half):.1f}-{100 * (centre + half):.1f}%" in line
    with pytest.raises(ValueError, match="no episodes"):
        landings_over([])


def test_summary_splits_the_miss_along_and_across():
    from locust_mjx.env.tasks import FixedTask
    from locust_mjx.evaluate.evaluation import Episode, summarize

    def episode(seed, x, y):  # a target 1 cm to the left: (0.5, 0.01)
        traj = hand_trajectory(final_x=x, final_y=y)
        m = M.jump_metrics(*traj, target=[0.5, 0.01, 0], start=[0, 0, 0], start_z=0.0)
        return Episode(FixedTask("over", 0.5, lateral=0.01), seed, m, {}, None)

    # rests at (0.53, +0.05) and (0.49, -0.01): off by (+3, +4) and (-1, -2) cm
    eps = [episode(0, 0.53, 0.05), episode(1, 0.49, -0.01)]
    (row,) = summarize(eps)
    assert eps[0].metrics.target_y == pytest.approx(0.01) and row["lateral_m"] == 0.01
    assert row["mean_error_cm"] == pytest.approx((5.0 + math.sqrt(5.0)) / 2, abs=1e-5)
    assert row["mean_overshoot_cm"] == pytest.approx(1.0, abs=1e-5)  # (+3 - 1) / 2
    assert row["along_sd_cm"] == pytest.approx(2.0, abs=1e-5)  # +3 and -1 around +1
    assert row["lateral_mean_cm"] == pytest.approx(1.0, abs=1e-5)  # (+4 - 2) / 2
    assert row["lateral_sd_cm"] == pytest.approx(3.0, abs=1e-5)  # +4 and -2 around +1
    other = {**row, "distance_m": 0.6, "mean_error_cm": 1.0}
    table = analysis.miss_components_markdown({"a": [row, other], "b": [row]}).splitlines()
    assert len(table) == 4 and table[0].count("along x: sd") == 2
    assert table[2] == ("| over | 50 cm | 3.62 cm | +1.00 cm | 2.00 cm | +1.00 cm | 3.00 cm "
                        "| 3.62 cm | +1.00 cm | 2.00 cm | +1.00 cm | 3.00 cm |")
    assert table[3].startswith("| over | 60 cm | 1.00 cm |") and table[3].endswith("| - | - |")
    del row["lateral_sd_cm"]  # an eval file from before the split
    with pytest.raises(ValueError, match="predates the split"):
        analysis.miss_components_markdown({"a": [row]})


def test_tasks_at_target_by_hand():
    # rows: tasks of 40 and 50 cm, two episodes each (m); 3% is 1.2 and 1.5 cm
    error = [[0.010, 0.012], [0.010, 0.031]]
    mean, ok = M.tasks_at_target(error, [[0, 0], [0, 0]], [0.4, 0.5])
    np.testing.assert_allclose(mean, [0.011, 0.0205])
    assert list(ok) == [True, False]  # the second has a landing past 3 cm (and a mean past 3%)
    _, ok = M.tasks_at_target([[0.010, 0.012]], [[0, 1]], [0.4])
    assert list(ok) == [False]  # a flip
    _, ok = M.tasks_at_target([[0.012, 0.013]], [[0, 0]], [0.4])
    assert list(ok) == [False]  # mean 1.25 cm is over 3% of 40 cm


def test_episode_shift_by_hand():
    def ev(errors, success):
        pairs = enumerate(zip(errors, success, strict=True))
        eps = [{"task": {"kind": "over", "distance": 0.5}, "seed": s, "error_cm": e,
                "success": ok, "flipped": False} for s, (e, ok) in pairs]
        row = {"type": "over", "distance_m": 0.5, "mean_error_cm": float(np.mean(errors)),
               "max_error_cm": max(errors), "mean_error_pct": float(np.mean(errors)) / 0.5,
               "flips": 0, "hits": 0}
        return {"episodes": eps, "summary": [row]}

    # the second evaluation moves two landings, one past 3 cm: its row leaves the target
    shift = analysis.episode_shift(ev([0.5, 0.5, 0.9], [True] * 3),
                                   ev([0.5, 1.0, 3.1], [True] * 2 + [False]))
    assert shift["identical"] == 1 and shift["max_cm"] == pytest.approx(2.2)
    assert shift["success_changed"] == 1 and shift["rows_at_target_changed"] == 1
    assert shift["row_mean_max_cm"] == pytest.approx(2.7 / 3)
    with pytest.raises(ValueError, match="different episodes"):
        analysis.episode_shift(ev([1.0], [True]), ev([1.0, 1.0], [True, True]))



def test_the_in_training_evaluation_counts_eval_pys_landings_over_by_hand():
    from locust_mjx.evaluate import mjx as mjx_eval

    # two tasks (40 and 50 cm), three starts each: a landing at 3 cm, a flip, a divergence
    out = {"distance": np.array([0.01, 0.02, 0.03, 0.01, 0.01, np.nan]),
           "flipped": np.array([0, 0, 0, 1, 0, 0]), "nonfinite": np.array([0, 0, 0, 0, 0, 1]),
           "hit": np.array([0, 1, 0, 0, 0, 0]), "return": np.zeros(6), "settled": np.zeros(6)}
    m = mjx_eval.summarize(out, [0.4, 0.5], 3)
    assert m["eval/landings_over"] == 3 / 6  # a hit is no landing over: eval.py counts it apart
    assert m["eval/hits"] == 1 and m["eval/flips"] == 1 and m["eval/nonfinite"] == 1
