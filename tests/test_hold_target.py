"""``EnvConfig.hold_target``: 'start' holds the start's own noisy joint angles instead of driving
them home (the PD law by hand), in the CPU twin and the MJX env alike; the default state keeps
no such field; and holding still turns the start far less than driving the joints home does
(CPU MuJoCo)."""

import jax
import numpy as np
import pytest

from locust_mjx.env import episode, scene
from locust_mjx.env import features as F
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.robot import scripted

HOLD = 20
TASK = FixedTask("flat", 0.5)


def test_the_hold_pd_drives_to_the_given_angles_by_hand():
    model = scene.load_model()
    frame = F.Frame.from_model(model)
    rng = np.random.default_rng(0)
    qpos, qvel = rng.normal(0, 0.1, (2, model.nq)), rng.normal(0, 1.0, (2, model.nv))
    action, hold_q = rng.uniform(-1, 1, (2, 9)), rng.normal(0, 0.2, (2, 9))
    out = episode.hold_override(action, qpos, qvel, np.array([2, 0]), frame, np, hold_q)
    want = np.clip(scripted.HOLD_KP * (hold_q[0] - qpos[0, frame.act_qadr])
                   - scripted.HOLD_KD * qvel[0, frame.act_dadr], -1, 1)
    np.testing.assert_allclose(out[0], want)
    np.testing.assert_array_equal(out[1], action[1])


def held(target: str, seeds) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Per seed: the yaw's turn over the hold (deg), the actuated joints' largest move (rad),
    and the reset's info's ``hold_q`` (None where it has none)."""
    twin = CpuLocustEnv(EnvConfig(hold_steps=HOLD, hold_target=target))
    act = twin.frame.act_qadr
    turns, moves, hold_qs = [], [], []
    for seed in seeds:
        twin.reset(jax.random.PRNGKey(seed), TASK.to_task())
        q0, yaw0 = twin.data.qpos[act].copy(), F.roll_pitch_yaw(twin.data.qpos[3:7].copy(), np)[2]
        hold_qs.append(None if "hold_q" not in twin.info else np.asarray(twin.info["hold_q"]))
        for _ in range(HOLD):
            twin.step(np.zeros(twin.model.nu))
        turns.append(np.degrees(F.roll_pitch_yaw(twin.data.qpos[3:7].copy(), np)[2] - yaw0))
        moves.append(np.abs(twin.data.qpos[act] - q0).max())
        if hold_qs[-1] is not None:
            np.testing.assert_allclose(hold_qs[-1], q0, atol=1e-6)  # the reset's own angles
    return np.array(turns), np.array(moves), hold_qs


def test_holding_the_start_keeps_its_angles_and_turns_it_less():
    seeds = range(10000, 10020)
    home_turn, home_move, home_q = held("home", seeds)
    start_turn, start_move, start_q = held("start", seeds)
    assert all(q is None for q in home_q) and all(q is not None for q in start_q)
    # toward home the joints move by their noise (0.05 rad a joint); held, they barely move
    assert np.median(home_move) > 0.03 > 0.01 > np.median(start_move)
    assert start_turn.std() < 0.5 * home_turn.std()
    with pytest.raises(ValueError, match="hold_target"):
        EnvConfig(hold_target="crouch")


@pytest.mark.timeout(600)
def test_the_mjx_env_holds_the_same_angles():
    from locust_mjx.env.locust_env import LocustEnv  # noqa: PLC0415

    env = LocustEnv(EnvConfig(hold_steps=3, hold_target="start"))
    state = jax.jit(env.reset)(jax.random.PRNGKey(2))
    qpos, qvel = np.asarray(state.data.qpos), np.asarray(state.data.qvel)
    np.testing.assert_array_equal(np.asarray(state.info["hold_q"]), qpos[env.frame.act_qadr])
    action = np.random.default_rng(2).uniform(-1, 1, 9).astype(np.float32)
    want = np.clip(scripted.HOLD_KP * (qpos[env.frame.act_qadr] - qpos[env.frame.act_qadr])
                   - scripted.HOLD_KD * qvel[env.frame.act_dadr], -1, 1)
    np.testing.assert_allclose(np.asarray(env.stored_action(state, action)), want, atol=1e-6)


def scripted_jump_spread(target: str, seeds) -> tuple[float, float, float]:
    """The scripted push (``scripted.jump_action``, forelimbs idle) from each seed's start after
    the 20-step hold toward ``target``: the along-x travel's mean and sd (cm) over 1.0 s, and
    the yaw's sd (deg) at its end."""
    from locust_mjx import constants as C  # noqa: PLC0415

    twin = CpuLocustEnv(EnvConfig(hold_steps=HOLD, hold_target=target))
    m = twin.model
    max_torque = float(m.actuator_gear[C.HIND_ACTUATOR_ID, 0])
    max_power = scripted.POWER_PER_GRAM * scripted.total_mass(m) * 1e3
    femur = twin.frame.act_dadr[-1]
    xs, yaws = [], []
    for seed in seeds:
        twin.reset(jax.random.PRNGKey(seed), TASK.to_task())
        for _ in range(HOLD):
            twin.step(np.zeros(m.nu))
        x0, t0 = twin.data.qpos[0], twin.data.time
        for _ in range(100):
            action = scripted.jump_action(twin.data.time - t0, twin.data.qvel[femur], max_torque,
                                          max_power)
            if any(twin.step(action)[2:4]):
                break
        xs.append(100 * (twin.data.qpos[0] - x0))
        yaws.append(np.degrees(F.roll_pitch_yaw(twin.data.qpos[3:7].copy(), np)[2]))
    return float(np.mean(xs)), float(np.std(xs)), float(np.std(yaws))


@pytest.mark.timeout(300)
def test_a_push_from_the_held_start_is_less_repeatable_as_docs_say():
    from pathlib import Path  # noqa: PLC0415

    docs = (Path(__file__).resolve().parents[1] / "docs" / "env.md").read_text()
    for target in ("home", "start"):
        x, x_sd, yaw_sd = scripted_jump_spread(target, range(2000, 2030))
        assert f"`{target}`: {x:.1f} ± {x_sd:.1f} cm, the yaw's sd {yaw_sd:.1f}°" in docs
