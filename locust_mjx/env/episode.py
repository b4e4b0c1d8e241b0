"""Episode logic shared by the MJX env, the CPU twin and the CPU MuJoCo batch: initial state,
and what one control step means (stage, reward, termination, metrics) once the physics has been
stepped. The step functions read their arrays along the last axis, so that the batch of
:mod:`locust_mjx.env.host_env` runs them once over a leading env axis (NumPy) where the MJX env
vmaps them over one env (JAX) and the twin calls them on one (NumPy)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from locust_mjx import constants as C
from locust_mjx.env import features as F
from locust_mjx.env import physics, rewards, scene
from locust_mjx.env.config import EnvConfig, PhysicsRanges
from locust_mjx.env.tasks import Task, sample_task
from locust_mjx.robot import scripted

PHYSICS_FOLD = 0x5EED


def choose_task(key, cfg: EnvConfig) -> Task:
    return cfg.fixed_task.to_task() if cfg.fixed_task is not None else sample_task(key, cfg.tasks)


def _quat_from_euler(roll, pitch, yaw):
    cr, sr = jnp.cos(roll / 2), jnp.sin(roll / 2)
    cp, sp = jnp.cos(pitch / 2), jnp.sin(pitch / 2)
    cy, sy = jnp.cos(yaw / 2), jnp.sin(yaw / 2)
    return jnp.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def initial_state(key, task: Task, cfg: EnvConfig, frame: F.Frame, home_qpos, nv: int):
    """(qpos, qvel, layout) at the start of an episode, with the configured noise (JAX)."""
    lay = scene.layout(task.kind, task.distance, task.height, task.depth, task.obstacle_x,
                       task.lateral, xp=jnp)
    n = cfg.noise
    k = jax.random.split(key, 7)

    def u(key, half, shape=()):
        return jax.random.uniform(key, shape, minval=-half, maxval=half)

    roll, pitch = u(k[0], n.tilt), u(k[1], n.tilt)
    qpos = jnp.asarray(home_qpos, dtype=jnp.float32)
    qpos = qpos.at[0:2].add(u(k[2], n.position, (2,)))
    # lift by what the tilt could push the feet into the ground (feet are within 10 cm of centre)
    qpos = qpos.at[2].add(lay.start_z + 0.1 * n.tilt)
    qpos = qpos.at[3:7].set(_quat_from_euler(roll, pitch, u(k[3], n.yaw)))
    fore_q = jnp.asarray(frame.act_qadr[:8])
    qpos = qpos.at[fore_q].add(u(k[4], n.joint, (8,)))
    qvel = jnp.zeros(nv, dtype=jnp.float32)
    qvel = qvel.at[0:3].set(u(k[5], n.lin_vel, (3,)))
    k6a, k6b = jax.random.split(k[6])
    qvel = qvel.at[3:6].set(u(k6a, n.ang_vel, (3,)))
    qvel = qvel.at[jnp.asarray(frame.act_dadr[:8])].set(u(k6b, n.joint_vel, (8,)))
    return qpos, qvel, lay


def initial_info(key, task: Task, lay: scene.Layout, qpos, hold_steps: int = 0,
                 ranges: PhysicsRanges | None = None, walk: bool = False,
                 hold_q=None) -> dict:
    """The per-episode bookkeeping that ``step`` reads and updates. ``hold_left`` counts the
    hold's steps down (0 throughout without a hold). ``air_steps`` (per foot, the control steps
    it has been in the air; the walking task's ``stride`` term reads it) is there only with
    ``walk``, so that the jump's state is as it was. ``physics`` (the episode's draw,
    :func:`locust_mjx.env.physics.draw`) and ``pending`` (the action a latency holds back) are there
    only with randomised ``ranges``: without them every env steps the one compiled model, not a
    model of its own. ``hold_q`` (the angles the hold drives the actuated joints to) is there
    only when it is given, under ``EnvConfig.hold_target`` 'start': the home crouch needs none."""
    randomised = {} if hold_q is None else {"hold_q": hold_q}
    if ranges is not None and not ranges.is_nominal():
        # a key of its own (a large fold-in, apart from the split keys of this episode), so
        # that the other draws stay as they are without randomisation
        randomised = {"physics": physics.draw(jax.random.fold_in(key, PHYSICS_FOLD), ranges),
                      "pending": jnp.zeros(9, jnp.float32)}
    if walk:  # the episode starts at rest on every foot
        randomised["air_steps"] = jnp.zeros(len(C.FOOT_GEOMS), jnp.float32)
    return {
        **randomised, "hold_left": jnp.int32(hold_steps),
        "rng": key, "task": task, "box_pos": lay.box_pos, "box_half": lay.box_half,
        "target_pos": lay.target_pos, "start_pos": jnp.stack([qpos[0], qpos[1], lay.start_z]),
        "stage": jnp.int32(F.TAKEOFF), "prev_action": jnp.zeros(9, jnp.float32),
        "still_steps": jnp.int32(0),
        "prev_dist": rewards.horizontal_distance(qpos[0:3], lay.target_pos, jnp),
    }


def start(key, task: Task, cfg: EnvConfig, frame: F.Frame, home_qpos, nv: int):
    """An episode's (qpos, qvel, layout, info) for ``task``: what every back end starts from
    (JAX; the CPU back ends evaluate it jitted and copy it into MuJoCo)."""
    k_init, k_next = jax.random.split(key)
    qpos, qvel, lay = initial_state(k_init, task, cfg, frame, home_qpos, nv)
    hold_q = qpos[jnp.asarray(frame.act_qadr)] if cfg.hold_target == "start" else None
    return qpos, qvel, lay, initial_info(k_next, task, lay, qpos, cfg.hold_steps, cfg.physics,
                                         walk=cfg.mode == "walk", hold_q=hold_q)


def sampled_start(key, cfg: EnvConfig, frame: F.Frame, home_qpos, nv: int):
    """:func:`start` of a task drawn from ``key`` (:func:`choose_task`), as every reset splits it."""
    k_task, k_rest = jax.random.split(key)
    return start(k_rest, choose_task(k_task, cfg), cfg, frame, home_qpos, nv)


def platform_top_allowed(kind):
    """Whether a touch of the obstacle box's top is allowed (it is ground on a platform, ``up``
    and ``down``) rather than a hit (``over``), for :func:`locust_mjx.env.features.contact_hits`."""
    return kind != scene.TASK_TYPES.index("over")


def observe(snap: F.Snapshot, info: dict, frame: F.Frame, xp, target_frame: str = "world"):
    # no stage while the hold lasts: the critic can tell steps whose action is ignored
    stage = xp.where(info["hold_left"] > 0, -1, info["stage"])
    return F.observation(snap, frame, info["task"].kind, info["start_pos"], info["target_pos"],
                         info["box_pos"], info["box_half"], stage, info["prev_action"], xp,
                         target_frame)


def hold_override(action, qpos, qvel, hold_left, frame: F.Frame, xp, hold_q=None):
    """``action``, or the hold PD's action on a step of the start's hold (``hold_left`` > 0),
    per env or a batch along the leading axes. What the motors get while a hold lasts
    (:func:`applied_action`), and what a replay row holds for such a step with
    ``LoopConfig.store_held_action``: the policy's action had no effect there, so the critic
    learns the value of what was done. ``hold_q``: the angles it drives to (the episode's
    ``info["hold_q"]``; None: the home crouch)."""
    hold = scripted.hold_action(qpos[..., frame.act_qadr], qvel[..., frame.act_dadr],
                                frame.q_home if hold_q is None else hold_q, xp)
    return xp.where(xp.asarray(hold_left)[..., None] > 0, hold, action)


def applied_action(action, qpos, qvel, info: dict, frame: F.Frame, xp):
    """The policy's (clipped) action as the episode's latency delays it, or the hold PD's while
    the episode's hold lasts."""
    action = physics.delayed(xp.clip(action, -1.0, 1.0), info, xp)
    return hold_override(action, qpos, qvel, info["hold_left"], frame, xp, info.get("hold_q"))


def remember_action(info: dict, action, xp) -> dict:
    """``info`` with the policy's (clipped) action kept for a latency's next step."""
    if "pending" not in info:
        return info
    return {**info, "pending": xp.asarray(xp.clip(action, -1.0, 1.0), dtype=xp.float32)}


def transition(snap: F.Snapshot, info: dict, action, step_energy, frame: F.Frame, cfg: EnvConfig,
               xp):
    """Stage, reward, termination and metrics after one control step.

    Returns (reward, terminated, metrics, info) with ``info`` updated (stage, counters, action).
    """
    start_z = info["start_pos"][..., 2]
    stage = F.next_stage(info["stage"], snap, start_z, frame, xp)
    target = info["target_pos"]
    dist = rewards.horizontal_distance(snap.pos, target, xp)
    flipped = (F.up_z(snap.quat, xp) < cfg.flip_up_z).astype(xp.float32)
    x_lo, x_hi, y_hi = cfg.bounds
    x, y, z = snap.pos[..., 0], snap.pos[..., 1], snap.pos[..., 2]
    out = (x < x_lo) | (x > x_hi) | (xp.abs(y) > y_hi) | (z < start_z - 0.5) | (z > 3.0)
    slow = ((xp.sqrt(xp.sum(snap.lin_vel**2, axis=-1)) < cfg.settle_speed)
            & (xp.sqrt(xp.sum(snap.ang_vel**2, axis=-1)) < 10 * cfg.settle_speed))
    ready = (stage == F.LANDING) if cfg.mode == "jump" else (dist < 0.05)
    still_steps = xp.where(slow & ready, info["still_steps"] + 1, 0)
    settled = ((still_steps >= cfg.settle_steps) & (flipped == 0)).astype(xp.float32)
    terms = rewards.weighted_terms(snap, stage, frame, cfg, target_pos=target, start_z=start_z,
                                   settled=settled, flipped=flipped, step_energy=step_energy,
                                   prev_dist=info["prev_dist"], xp=xp,
                                   air_steps=info.get("air_steps"))
    reward = sum(terms.values())
    terminated = ((flipped > 0) | out | (settled > 0)).astype(xp.float32)
    rpy = F.roll_pitch_yaw(snap.quat, xp)
    metrics = {
        **terms, "stage": stage.astype(xp.float32), "energy": step_energy, "distance": dist,
        "height": z - start_z, "roll": rpy[..., 0], "pitch": rpy[..., 1],
        "flipped": flipped, "out_of_bounds": out.astype(xp.float32), "settled": settled,
        "torso_hit": snap.torso_hit, "leg_hit": snap.leg_hit,
        "obstacle_hit": xp.maximum(snap.torso_hit, snap.leg_hit),
        "took_off": ((info["stage"] == F.TAKEOFF) & (stage == F.SOARING)).astype(xp.float32),
        "touched_down": ((info["stage"] == F.SOARING) & (stage == F.LANDING)).astype(xp.float32),
    }
    info = {**info, "stage": stage, "prev_action": xp.asarray(action, dtype=xp.float32),
            "still_steps": still_steps, "prev_dist": dist,
            "hold_left": xp.maximum(info["hold_left"] - 1, 0)}
    if "air_steps" in info:
        info["air_steps"] = xp.where(snap.feet > 0, 0.0, info["air_steps"] + 1.0).astype(xp.float32)
    return reward, terminated, metrics, info
