"""Each reward term against a hand computation on constructed states (NumPy, no physics)."""

import math

import numpy as np
import pytest

from locust_mjx.env import features as F
from locust_mjx.env import rewards
from locust_mjx.env.config import EnvConfig, RewardWeights


def frame():
    return F.Frame(act_qadr=np.arange(9), act_dadr=np.arange(9), gear=np.ones(9),
                   q_home=np.zeros(9), home_z=0.065, femur_max=1.2, foot_geoms=np.arange(6),
                   leg_geoms=np.arange(0), torso_geom=0, floor_geom=0, obstacle_geom=0, timestep=0.001)


def snap(pos=(0.0, 0.0, 0.065), ang_vel=(0.0, 0.0, 0.0), q=None, qd=None, feet=1.0, hit=0.0):
    return F.Snapshot(pos=np.array(pos), quat=np.array([1.0, 0, 0, 0]), lin_vel=np.zeros(3),
                      ang_vel=np.array(ang_vel), q=np.zeros(9) if q is None else np.array(q),
                      qd=np.zeros(9) if qd is None else np.array(qd), feet=np.full(6, feet),
                      torso_ground=np.float32(0), torso_obstacle=np.float32(hit),
                      torso_hit=np.float32(hit), leg_hit=np.float32(0))


def terms(s, stage, cfg=None, settled=0.0, flipped=0.0, energy=0.0, prev_dist=0.5):
    return rewards.weighted_terms(s, stage, frame(), cfg or EnvConfig(), target_pos=np.array(
        [0.5, 0.0, 0.0]), start_z=0.0, settled=settled, flipped=flipped, step_energy=energy,
        prev_dist=prev_dist, xp=np)


def test_tracking_grows_as_the_target_nears():
    far, near = terms(snap(pos=(0.0, 0, 0.1)), 1), terms(snap(pos=(0.4, 0, 0.1)), 1)
    assert far["reward/track"] == pytest.approx(math.exp(-0.5 / 0.2))
    assert near["reward/track"] == pytest.approx(math.exp(-0.1 / 0.2))
    # tracking is horizontal: height does not matter
    assert terms(snap(pos=(0.4, 0, 0.4)), 1)["reward/track"] == pytest.approx(math.exp(-0.5))


def test_cooperation_penalises_rate_mismatch_only_at_takeoff():
    qd = [5.0] * 8 + [30.0]  # forelimbs at 0.5 of their scale, femur at 1.5 of its scale
    expected = -0.5 * (5.0 / 10.0 - 30.0 / 20.0) ** 2
    assert terms(snap(qd=qd), F.TAKEOFF)["reward/cooperation"] == pytest.approx(expected)
    assert terms(snap(qd=qd), F.SOARING)["reward/cooperation"] == 0.0
    matched = [10.0] * 8 + [20.0]
    assert terms(snap(qd=matched), F.TAKEOFF)["reward/cooperation"] == pytest.approx(0.0)


def test_posture_penalises_body_rates():
    t = terms(snap(ang_vel=(1.0, 2.0, 3.0)), F.LANDING)
    assert t["reward/posture"] == pytest.approx(-0.05 * (1 + 4 + 9) / 100)


def test_recontraction_above_threshold_in_air_and_landing():
    q = [0.0] * 8 + [0.6]  # half of full extension
    high, low = snap(pos=(0.2, 0, 0.3), q=q), snap(pos=(0.2, 0, 0.1), q=q)
    assert terms(high, F.SOARING)["reward/recontract"] == pytest.approx(-0.5 * 0.25)
    assert terms(high, F.LANDING)["reward/recontract"] == pytest.approx(-0.5 * 0.25)
    assert terms(high, F.TAKEOFF)["reward/recontract"] == 0.0
    assert terms(low, F.SOARING)["reward/recontract"] == 0.0


def test_terminal_terms():
    settled = terms(snap(pos=(0.47, 0, 0.06)), F.LANDING, settled=1.0)
    assert settled["reward/settle"] == pytest.approx(50.0 * math.exp(-0.03 / 0.03))
    assert terms(snap(), F.LANDING, flipped=1.0)["reward/flip"] == -20.0
    assert terms(snap(hit=1.0), F.TAKEOFF)["reward/hit"] == -1.0


def test_landing_precision_pays_every_landing_step_only():
    cfg = EnvConfig(weights=RewardWeights(landing=2.0))
    s = snap(pos=(0.47, 0.04, 0.06))  # 5 cm from the target at (0.5, 0)
    assert terms(s, F.LANDING, cfg=cfg)["reward/landing"] == pytest.approx(2.0 * math.exp(-0.05 / 0.03))
    assert terms(s, F.SOARING, cfg=cfg)["reward/landing"] == 0.0
    assert terms(s, F.TAKEOFF, cfg=cfg)["reward/landing"] == 0.0
    assert terms(s, F.LANDING)["reward/landing"] == 0.0  # off by default


def test_traction_penalises_the_push_excess_at_take_off_only():
    cfg = EnvConfig(weights=RewardWeights(traction=3.0))
    s = snap().replace(push_excess=np.float32(0.4))
    assert terms(s, F.TAKEOFF, cfg=cfg)["reward/traction"] == pytest.approx(-1.2)
    assert terms(s, F.SOARING, cfg=cfg)["reward/traction"] == 0.0
    assert terms(s, F.LANDING, cfg=cfg)["reward/traction"] == 0.0
    assert terms(s, F.TAKEOFF)["reward/traction"] == 0.0  # off by default


def test_walking_terms():
    cfg = EnvConfig(weights=RewardWeights(energy=0.5, flight=1.0, progress=20.0))
    t = terms(snap(pos=(0.1, 0, 0.065), feet=0.0), F.TAKEOFF, cfg=cfg, energy=0.2, prev_dist=0.45)
    assert t["reward/energy"] == pytest.approx(-0.1)
    assert t["reward/flight"] == -1.0
    assert t["reward/progress"] == pytest.approx(20.0 * (0.45 - 0.4))


def test_jca_star_removes_the_sim_terms():
    s = snap(pos=(0.2, 0, 0.3), ang_vel=(1, 1, 1), q=[0.0] * 8 + [0.6], qd=[5.0] * 8 + [30.0])
    with_sim = terms(s, F.SOARING) | {"reward/cooperation": terms(s, F.TAKEOFF)["reward/cooperation"]}
    without = terms(s, F.SOARING, cfg=EnvConfig(sim=False))
    without_takeoff = terms(s, F.TAKEOFF, cfg=EnvConfig(sim=False))
    for name in ("cooperation", "posture", "recontract"):
        assert with_sim[f"reward/{name}"] != 0.0
        assert without[f"reward/{name}"] == 0.0 and without_takeoff[f"reward/{name}"] == 0.0
    assert without["reward/track"] == with_sim["reward/track"]


def test_stage_detection_rules():
    f = frame()
    standing, lifted = snap(pos=(0, 0, 0.065)), snap(pos=(0, 0, 0.2), feet=0.0)
    assert F.next_stage(F.TAKEOFF, standing, 0.0, f, np) == F.TAKEOFF
    # feet off but not risen (a hop of the feet): still take-off
    assert F.next_stage(F.TAKEOFF, snap(pos=(0, 0, 0.07), feet=0.0), 0.0, f, np) == F.TAKEOFF
    assert F.next_stage(F.TAKEOFF, lifted, 0.0, f, np) == F.SOARING
    assert F.next_stage(F.SOARING, lifted, 0.0, f, np) == F.SOARING
    assert F.next_stage(F.SOARING, snap(pos=(0.4, 0, 0.1)), 0.0, f, np) == F.LANDING
    assert F.next_stage(F.LANDING, lifted, 0.0, f, np) == F.LANDING  # never goes back


def test_bearing_penalises_the_sideways_miss_of_the_flight_line_in_the_air_only():
    """Against plane geometry: where the torso's horizontal flight line crosses the line through
    the target across its direction, and how far from the target that is."""
    cfg = EnvConfig(weights=RewardWeights(bearing=2.0))
    target = np.array([0.5, 0.0])
    for pos, vel in (((0.1, 0.0), (2.0, 0.1)), ((0.2, 0.03), (1.5, -0.2)), ((0.0, -0.02), (1.0, 0.0))):
        pos, vel = np.array(pos), np.array(vel)
        u = (target - pos) / np.linalg.norm(target - pos)
        t = (target - pos) @ u / (vel @ u)
        offset = pos + t * vel - target
        across = abs(offset[0] * u[1] - offset[1] * u[0])
        s = snap(pos=(*pos, 0.1)).replace(lin_vel=np.array([*vel, 0.4]))
        expected = 2.0 * (math.exp(-across / 0.03) - 1.0)
        assert terms(s, F.SOARING, cfg=cfg)["reward/bearing"] == pytest.approx(expected)
        assert terms(s, F.TAKEOFF, cfg=cfg)["reward/bearing"] == 0.0
        assert terms(s, F.LANDING, cfg=cfg)["reward/bearing"] == 0.0
        assert terms(s, F.SOARING)["reward/bearing"] == 0.0  # off by default
    away = 2.0 * (math.exp(-1.0 / 0.03) - 1.0)  # the cap: 1 m
    for vel in ((0.0, 0.0), (-1.0, 0.0), (0.0, 1.0)):
        s = snap(pos=(0.1, 0.0, 0.1)).replace(lin_vel=np.array([*vel, 1.0]))
        assert terms(s, F.SOARING, cfg=cfg)["reward/bearing"] == pytest.approx(away)
