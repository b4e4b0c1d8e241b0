"""The walking task's reward (docs/walking.md): each term against a hand computation, the reward's
ranking of crafted gaits (an alternating walk above a shuffle, a belly crawl, a hop and a flip),
the scripted jump against standing in CPU MuJoCo, MJX against the twin, the walking metrics, and
the jump's reward left as it was."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.env import episode, rewards, scene
from locust_mjx.env import features as F
from locust_mjx.env.config import WALK_TERMS, EnvConfig, InitNoise, RewardWeights, walk_config
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import metrics as M
from locust_mjx.evaluate import walking
from locust_mjx.robot import scripted
from locust_mjx.robot.model import total_mass

HOME_Z = 0.065
WALK = walk_config()
JUMP_KEYS = {f"reward/{k}" for k in ("track", "cooperation", "posture", "recontract", "settle",
                                     "landing", "traction", "bearing", "flip", "hit", "energy", "flight",
                                     "progress")}


def frame():
    return F.Frame(act_qadr=np.arange(9), act_dadr=np.arange(9), gear=np.ones(9),
                   q_home=np.zeros(9), home_z=HOME_Z, femur_max=1.2, foot_geoms=np.arange(6),
                   leg_geoms=np.arange(0), torso_geom=0, floor_geom=0, obstacle_geom=0,
                   timestep=0.001)


def pitched(theta):
    """The quaternion of a torso pitched by ``theta`` about y: its up vector's z is cos(theta)."""
    return np.array([math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0])


def snap(x=0.0, z=HOME_Z, theta=0.0, feet=(1, 1, 1, 1, 1, 1)):
    return F.Snapshot(pos=np.array([x, 0.0, z]), quat=pitched(theta), lin_vel=np.zeros(3),
                      ang_vel=np.zeros(3), q=np.zeros(9), qd=np.zeros(9),
                      feet=np.asarray(feet, np.float32), torso_ground=np.float32(0),
                      torso_obstacle=np.float32(0), torso_hit=np.float32(0),
                      leg_hit=np.float32(0))


def walk_terms(s, prev_dist=0.5, air_steps=(0, 0, 0, 0, 0, 0), cfg=WALK):
    return rewards.weighted_terms(s, F.TAKEOFF, frame(), cfg, target_pos=np.array([0.5, 0, 0]),
                                  start_z=0.0, settled=0.0, flipped=0.0, step_energy=0.0,
                                  prev_dist=prev_dist, xp=np,
                                  air_steps=np.asarray(air_steps, np.float32))


# --- each term by hand ------------------------------------------------------------------------
def test_pace_is_progress_over_a_walking_step_capped_both_ways():
    step = WALK.walk_speed * WALK.control_dt  # 1.5 mm
    assert walk_terms(snap(x=0.001))["reward/pace"] == pytest.approx(0.001 / step)
    assert walk_terms(snap(x=0.02))["reward/pace"] == pytest.approx(1.0)  # a lunge: no more
    assert walk_terms(snap(x=-0.02))["reward/pace"] == pytest.approx(-1.0)
    # pace is toward the target: past it, going on is going away
    assert walk_terms(snap(x=0.501), prev_dist=0.0)["reward/pace"] == pytest.approx(-0.001 / step)


def test_upright_and_body_height():
    t = walk_terms(snap(theta=math.pi / 3, z=HOME_Z - 0.02))
    assert t["reward/upright"] == pytest.approx(2.0 * (math.cos(math.pi / 3) - 1.0))
    assert t["reward/body_height"] == pytest.approx(1.0 * (math.exp(-1.0) - 1.0))
    level = walk_terms(snap())
    assert level["reward/upright"] == pytest.approx(0.0) and level["reward/body_height"] == 0.0
    # bounded: a torso on the floor costs at most the weight, as does a torso high in a hop
    assert walk_terms(snap(z=0.01))["reward/body_height"] == pytest.approx(-1.0, abs=1e-3)
    assert walk_terms(snap(z=0.2))["reward/body_height"] == pytest.approx(-1.0)


def test_stride_credits_touchdowns_after_a_swing_times_the_pace():
    # feet 1, 2 and 5 land after 8, 12 and 20 steps in the air (0.08, 0.12, 0.2 s): credits
    # (0.08 - 0.04) / 0.08 = 0.5, 1 and 1; foot 3 lands after 3 steps (0.03 s): flicker, 0
    air = (0, 8, 12, 3, 0, 20)
    pace = 0.001 / (WALK.walk_speed * WALK.control_dt)
    t = walk_terms(snap(x=0.001), air_steps=air)
    assert t["reward/stride"] == pytest.approx(2.5 * pace)
    # a foot still in the air earns nothing at its touch-down yet
    lifted = walk_terms(snap(x=0.001, feet=(1, 0, 1, 1, 1, 1)), air_steps=air)
    assert lifted["reward/stride"] == pytest.approx(2.0 * pace)
    # the landing of a hop (every foot was in the air), stepping in place or backwards: nothing
    assert walk_terms(snap(x=0.001), air_steps=(9, 8, 12, 3, 30, 20))["reward/stride"] == 0.0
    assert walk_terms(snap(x=0.0), air_steps=air)["reward/stride"] == 0.0
    assert walk_terms(snap(x=-0.001), air_steps=air)["reward/stride"] == 0.0


def test_air_steps_count_each_foots_steps_in_the_air():
    info = start_info()
    assert np.all(info["air_steps"] == 0)
    for feet, expected in (((0, 1, 1, 1, 1, 1), (1, 0, 0, 0, 0, 0)),
                           ((0, 0, 1, 1, 1, 1), (2, 1, 0, 0, 0, 0)),
                           ((1, 0, 1, 1, 1, 1), (0, 2, 0, 0, 0, 0))):
        _, _, _, info = episode.transition(snap(feet=feet), info, np.zeros(9), np.float32(0),
                                          frame(), WALK, np)
        np.testing.assert_array_equal(info["air_steps"], expected)
    assert info["air_steps"].dtype == np.float32


def test_walk_config_and_its_errors():
    assert WALK.mode == "walk" and WALK.weights.track == 0 and WALK.weights.pace == 1
    assert WALK.episode_steps() == 800 and WALK.hold_steps == 20 and WALK.flip_up_z == 0.5
    with pytest.raises(ValueError, match="RewardWeights.stride = 1.0 is a walking term"):
        EnvConfig(weights=RewardWeights(stride=1.0))
    with pytest.raises(ValueError, match="min_swing_s = 0.2 and full_swing_s = 0.12"):
        walk_config(min_swing_s=0.2)
    with pytest.raises(ValueError, match="walk_speed = 0.0"):
        walk_config(walk_speed=0.0)
    with pytest.raises(ValueError, match="needs air_steps"):
        rewards.weighted_terms(snap(), F.TAKEOFF, frame(), WALK, target_pos=np.zeros(3),
                               start_z=0.0, settled=0.0, flipped=0.0, step_energy=0.0,
                               prev_dist=0.5, xp=np)


# --- the jump's reward is as it was -----------------------------------------------------------
def test_the_jump_reward_has_no_walking_term_and_its_old_values():
    cfg = EnvConfig()
    t = rewards.weighted_terms(snap(x=0.4, z=0.1), F.SOARING, frame(), cfg,
                               target_pos=np.array([0.5, 0, 0]), start_z=0.0, settled=0.0,
                               flipped=0.0, step_energy=0.2, prev_dist=0.45, xp=np)
    assert set(t) == JUMP_KEYS
    assert t["reward/track"] == pytest.approx(math.exp(-0.1 / 0.2))
    assert sum(t.values()) == pytest.approx(math.exp(-0.5))  # every other jump term is 0 here
    info = episode.initial_info(jax.random.PRNGKey(0), FixedTask().to_task(), layout(FixedTask()),
                                jnp.zeros(7))
    assert "air_steps" not in info


# --- the ranking of crafted gaits -------------------------------------------------------------
T = 300
GAMMA = 0.99


def layout(task):
    return scene.layout(scene.TASK_TYPES.index(task.kind), task.distance, task.height, task.depth,
                        task.obstacle_x, task.lateral, xp=jnp)


def start_info(cfg=WALK):
    task = FixedTask("flat", 0.5)
    info = episode.initial_info(jax.random.PRNGKey(0), task.to_task(), layout(task),
                                jnp.array([0, 0, HOME_Z, 1, 0, 0, 0.0]), walk=cfg.mode == "walk")
    return jax.tree.map(np.asarray, info)


def episode_return(snaps, energy=0.01):
    """(discounted, undiscounted) return of a sequence of snapshots through the episode's
    transition, up to its termination."""
    info, disc, total = start_info(), 0.0, 0.0
    for t, s in enumerate(snaps):
        r, done, _, info = episode.transition(s, info, np.zeros(9), np.float32(energy), frame(),
                                              WALK, np)
        disc, total = disc + GAMMA**t * float(r), total + float(r)
        if done:
            break
    return disc, total


SPEED = 0.12  # m/s: 4 of 5 of the pace's full speed
DT = WALK.control_dt


def alternating_feet(t, period=30):
    """Diagonal fore pairs in turn, 15 steps (0.15 s) of swing each, the hind feet down."""
    first = (t % period) < period // 2
    return (0, 1, 1, 0, 1, 1) if first else (1, 0, 0, 1, 1, 1)


def gait(t):
    return snap(x=SPEED * DT * t, feet=alternating_feet(t))


def shuffle(t):
    return snap(x=SPEED * DT * t)


def crawl(t):
    return snap(x=SPEED * DT * t, z=0.025, feet=alternating_feet(t))


def hop(t, period=30):
    """15 steps of flight at twice the walk's speed, 15 of stance: the same mean speed, the torso
    up to 3 cm above its standing height in the air."""
    k, phase = divmod(t, period)
    flight = phase < period // 2
    x = SPEED * DT * period * k + (2 * SPEED * DT * phase if flight else SPEED * DT * period)
    z = HOME_Z + (0.03 * math.sin(math.pi * phase / (period // 2)) if flight else 0.0)
    return snap(x=x, z=z, feet=(0,) * 6 if flight else (1,) * 6)


def tumble(t):
    """A forward roll at 3 rad/s carrying the torso at 0.3 m/s."""
    return snap(x=0.3 * DT * t, theta=3.0 * DT * t, feet=(1, 1, 0, 0, 1, 1))


@pytest.mark.parametrize("other", [shuffle, crawl, hop, tumble])
def test_an_upright_alternating_gait_earns_more_than(other):
    walk = episode_return([gait(t) for t in range(T)])
    worse = episode_return([other(t) for t in range(T)])
    assert walk[0] > worse[0] + 1.0 and walk[1] > worse[1] + 1.0, (walk, worse)


def test_the_tumble_ends_as_a_flip_at_60_degrees():
    info = start_info()
    for t in range(T):
        _, done, m, info = episode.transition(tumble(t), info, np.zeros(9), np.float32(0),
                                              frame(), WALK, np)
        if done:
            break
    assert m["flipped"] == 1.0 and m["reward/flip"] == -100.0
    assert 3.0 * DT * t == pytest.approx(math.pi / 3, abs=0.03)


# --- real physics: the scripted jump against standing -----------------------------------------
@pytest.fixture(scope="module")
def twin():
    return CpuLocustEnv(walk_config(noise=InitNoise(0, 0, 0, 0, 0, 0, 0)))


def play(twin, controller, steps=300):
    """Return and walking metrics of a controller (step, data -> action) in the twin, on the
    50 cm walk."""
    twin.reset(jax.random.PRNGKey(0), FixedTask("flat", 0.5).to_task())
    total, rows = 0.0, []
    for step in range(steps):
        _, r, term, trunc, m = twin.step(controller(step, twin.data))
        total += r
        d = twin.data
        rows.append((d.qpos[:3].copy(), F.roll_pitch_yaw(d.qpos[3:7], np),
                     F.touching(d.contact.geom, d.contact.dist, twin.frame, np)[:6],
                     m["energy"], m["flipped"]))
        if term or trunc:
            break
    pos, rpy, feet, energy, flips = (np.array(c) for c in zip(*rows, strict=True))
    return total, M.walk_metrics(pos, rpy, feet, energy, twin.info["target_pos"],
                                 twin.info["start_pos"], 0.0, twin.frame.home_z, flips)


def test_the_scripted_jump_earns_less_than_standing_still(twin):
    qa, da, home = twin.frame.act_qadr, twin.frame.act_dadr, twin.frame.q_home

    def stand(_, d):
        return scripted.hold_action(d.qpos[qa], d.qvel[da], home)

    max_torque = float(twin.model.actuator_gear[8, 0])
    max_power = scripted.POWER_PER_GRAM * total_mass(twin.model) * 1e3

    def jump(step, d):
        if step < WALK.hold_steps:
            return stand(step, d)
        return scripted.jump_action((step - WALK.hold_steps) * DT, d.qvel[da[-1]], max_torque,
                                    max_power)

    stood, still = play(twin, stand)
    jumped, leap = play(twin, jump)
    assert jumped < stood - 5.0, (jumped, stood)
    assert still.support == 1.0 and not still.flipped and still.min_height > 0.95
    assert still.travelled_m < 0.01 and not still.walked
    assert leap.support < M.WALK_MIN_SUPPORT and leap.travelled_m > 0.3 and not leap.walked


# --- MJX against the twin ---------------------------------------------------------------------
def test_mjx_walk_reward_agrees_with_the_twin():
    from locust_mjx.env.locust_env import LocustEnv

    cfg = walk_config(noise=InitNoise(0, 0, 0, 0, 0, 0, 0), hold_steps=2)
    env, twin = LocustEnv(cfg), CpuLocustEnv(cfg)
    key, task = jax.random.PRNGKey(1), FixedTask("flat", 0.5).to_task()
    reset, step = jax.jit(env.reset_with_task), jax.jit(env.step)
    state = reset(key, task)
    twin.reset(key, task)
    t = np.arange(12)[:, None]
    actions = (0.6 * np.sin(0.8 * t + np.arange(9)[None])).astype(np.float32)
    longest = 0.0
    for a in actions:
        state = step(state, jnp.asarray(a))
        _, r, *_, m = twin.step(a)
        for name in WALK_TERMS:
            assert float(state.metrics[f"reward/{name}"]) == pytest.approx(
                m[f"reward/{name}"], rel=0.05, abs=0.03), name
        assert float(state.reward) == pytest.approx(r, rel=0.05, abs=0.05)
        longest = max(longest, float(twin.info["air_steps"].max()))
    assert longest >= 5  # these actions lift feet: the counters were exercised
    np.testing.assert_array_equal(np.asarray(state.info["air_steps"]), twin.info["air_steps"])


# --- the walking metrics by hand --------------------------------------------------------------
FEET = np.array([[1, 1, 1, 1],   # start: every foot down
                 [0, 1, 1, 1],   # foot 0 lifts
                 [1, 0, 1, 1],   # 0 lands, 1 lifts: touch-down {0}
                 [1, 1, 0, 1],   # 1 lands: {1} after {0}, an alternation
                 [1, 1, 1, 1],   # 2 lands: {2}, another
                 [0, 0, 0, 0],   # a hop
                 [1, 1, 1, 1],   # lands from it: no support the step before, not counted
                 [1, 1, 1, 0],
                 [1, 1, 1, 1]])  # 3 lands: {3} after {2}, a third


def test_touchdowns_support_and_alternations_by_hand():
    down = M.touchdown_flags(FEET)
    assert down.sum() == 8 and not down[0].any() and down[6].all()
    assert M.support_fraction(FEET) == pytest.approx(8 / 9)
    assert M.touchdown_alternations(FEET) == 3
    tapping = np.array([[1, 1], [0, 1], [1, 1], [0, 1], [1, 1]])
    assert M.touchdown_alternations(tapping) == 0 and M.touchdown_flags(tapping).sum() == 2
    with pytest.raises(ValueError, match=r"feet must be \(steps, feet\)"):
        M.support_fraction(np.ones(5))


def test_walk_metrics_by_hand():
    n = len(FEET)
    pos = np.c_[np.linspace(0.0, 0.48, n), np.zeros(n), [0.06] * 4 + [0.03] + [0.06] * 4]
    rpy = np.zeros((n, 3))
    rpy[3, 1] = 0.5
    m = M.walk_metrics(pos, rpy, FEET, np.full(n, 0.1), (0.5, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0,
                       0.06)
    assert m.error_cm == pytest.approx(2.0) and m.travelled_m == pytest.approx(0.48)
    assert m.mean_height == pytest.approx((8 + 0.5) / 9) and m.min_height == pytest.approx(0.5)
    assert m.max_pitch_deg == pytest.approx(math.degrees(0.5)) and not m.flipped
    assert m.touchdowns == 8 and m.alternations == 3
    assert m.energy_per_10cm_j == pytest.approx(0.9 / 4.8)
    # short of a walk: a hop (support 8/9), the body down to half its height, 3 alternations
    assert not m.walked
    assert M.walked(0.02, False, 1.0, 0.8, 4) and not M.walked(0.06, False, 1.0, 0.8, 4)
    assert not M.walked(0.02, True, 1.0, 0.8, 4) and not M.walked(0.02, False, 1.0, 0.5, 4)
    flipped = M.walk_metrics(pos, rpy, FEET, np.zeros(n), (0.5, 0, 0), (0, 0, 0), 0.0, 0.06,
                             env_flipped=np.r_[np.zeros(n - 1), 1])
    assert flipped.flipped
    with pytest.raises(ValueError, match="one row per step"):
        M.walk_metrics(pos[:-1], rpy, FEET, np.zeros(n), (0.5, 0, 0), (0, 0, 0), 0.0, 0.06)
    with pytest.raises(ValueError, match="standing height 0.0 m"):
        M.height_ratio([0.1], 0.0, 0.0)


def test_walk_summary_and_table():
    base = M.WalkMetrics(error_cm=2.0, travelled_m=0.48, flipped=False, max_roll_deg=1.0,
                         max_pitch_deg=2.0, mean_height=0.95, min_height=0.8, support=1.0,
                         touchdowns=40, alternations=30, energy_j=4.0, energy_per_10cm_j=0.8,
                         walked=True)
    worse = dataclasses.replace(base, error_cm=30.0, flipped=True, min_height=0.3, walked=False,
                                alternations=10)
    rows = walking.summarize_walks([(0.5, 0, base), (0.5, 1, worse), (0.7, 0, base)])
    assert [r["distance_m"] for r in rows] == [0.5, 0.7]
    assert rows[0]["walked"] == 1 and rows[0]["flips"] == 1
    assert rows[0]["mean_error_cm"] == pytest.approx(16.0) and rows[0]["min_height"] == 0.3
    assert rows[0]["mean_alternations"] == pytest.approx(20.0)
    table = walking.table_markdown(rows)
    assert "| 50 cm | 2 | 1 | 1 | 16.0 cm |" in table and table.count("\n") == 3
