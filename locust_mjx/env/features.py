"""What the env reads off the physics state, shared by the MJX env and the CPU twin.

Every function takes ``xp`` (``jax.numpy`` or ``numpy``) so that one code path serves both, and
reads its arrays along their last axis, so that the same code also serves a batch of envs with a
leading env axis (the CPU MuJoCo batch of :mod:`locust_mjx.env.host_env`; under ``vmap`` there is
none). :class:`Snapshot` holds the few quantities the observation, stages and rewards need.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from flax import struct

from locust_mjx import constants as C

CONTACT_DIST = 0.0  # m: touching = penetrating; CPU MuJoCo only lists contacts within margin (0)
LIFT = 0.01  # m: the torso must rise this much above its standing height to be airborne
# |z| of a contact normal below this: the contact is on a box's side, not on its top (a box's
# normals are along its axes, so anything but a corner contact is 0 or 1)
SIDE_NORMAL_Z = 0.5


@dataclass(frozen=True)
class Frame:
    """Indices and constants read once from the compiled model."""

    act_qadr: np.ndarray  # qpos address of each actuated joint, in actuator order
    act_dadr: np.ndarray  # qvel address of each actuated joint
    gear: np.ndarray  # torque per unit action
    q_home: np.ndarray  # actuated joint angles in ``home``
    home_z: float  # torso height standing in ``home``
    femur_max: float  # femur angle at full extension
    foot_geoms: np.ndarray
    leg_geoms: np.ndarray  # every other robot geom that collides (the links)
    torso_geom: int
    floor_geom: int
    obstacle_geom: int
    timestep: float

    @classmethod
    def from_model(cls, m: mujoco.MjModel) -> Frame:
        joints = [m.joint(j).id for j in C.ACTUATED_JOINTS]
        qadr = np.array([m.jnt_qposadr[j] for j in joints])
        key = m.key(C.HOME_KEY)
        feet, torso = [m.geom(g).id for g in C.FOOT_GEOMS], m.geom(C.TORSO_GEOM).id
        # the robot's geoms are the only ones with a contype (the world's have conaffinity)
        legs = [g for g in range(m.ngeom) if m.geom_contype[g] and g not in feet and g != torso]
        return cls(
            act_qadr=qadr, act_dadr=np.array([m.jnt_dofadr[j] for j in joints]),
            gear=m.actuator_gear[:, 0].copy(), q_home=key.qpos[qadr].copy(),
            home_z=float(key.qpos[2]), femur_max=float(m.jnt_range[m.joint(C.FEMUR).id, 1]),
            foot_geoms=np.array(feet), leg_geoms=np.array(legs, dtype=np.int64),
            torso_geom=torso, floor_geom=m.geom(C.FLOOR_GEOM).id,
            obstacle_geom=m.geom(C.OBSTACLE_GEOM).id, timestep=float(m.opt.timestep))


@struct.dataclass
class Snapshot:
    pos: Any  # (3,) torso position, world
    quat: Any  # (4,) torso orientation (w, x, y, z)
    lin_vel: Any  # (3,) torso linear velocity, world
    ang_vel: Any  # (3,) torso angular velocity, body frame
    q: Any  # (9,) actuated joint angles
    qd: Any  # (9,) actuated joint velocities
    feet: Any  # (6,) 1.0 where a foot touches the world
    torso_ground: Any  # () 1.0 where the torso touches the floor
    torso_obstacle: Any  # () 1.0 where the torso touches the obstacle (any face)
    torso_hit: Any  # () 1.0 where the torso hit the obstacle in the step (:func:`contact_hits`)
    leg_hit: Any  # () 1.0 where a link (not a foot) hit it in the step
    push_excess: Any = 0.0  # () the step's push beyond a friction cone (:func:`push_excess`)


def touch_pairs(frame: Frame) -> list[tuple[int, tuple[int, ...]]]:
    """(geom, geoms it may touch) for each contact flag of a :class:`Snapshot`, in the order
    of :func:`touching`: the six feet with the floor or the obstacle, the torso with the floor,
    the torso with the obstacle."""
    world = (frame.floor_geom, frame.obstacle_geom)
    return ([(int(f), world) for f in frame.foot_geoms]
            + [(frame.torso_geom, (frame.floor_geom,)), (frame.torso_geom, (frame.obstacle_geom,))])


def pair_hits(geom, dist, frame: Frame, xp):
    """(..., contacts, flags) booleans: contact i is a touch of flag j's pair (contact arrays of
    any length, one env's or a whole batch's; ``geom`` may lack the leading axes of ``dist``)."""
    g0, g1 = geom[..., 0], geom[..., 1]
    near = dist < CONTACT_DIST
    cols = []
    for a, b_set in touch_pairs(frame):
        hit = xp.zeros_like(near)
        for b in b_set:
            hit = hit | (((g0 == a) & (g1 == b)) | ((g0 == b) & (g1 == a)))
        cols.append(hit & near)
    return xp.stack(cols, axis=-1)


def touching(geom, dist, frame: Frame, xp):
    """(..., flags) 1.0 where each pair of :func:`touch_pairs` touches, from one env's contacts
    (the last axis of ``dist``)."""
    return xp.any(pair_hits(geom, dist, frame, xp), axis=-2).astype(xp.float32)


def contact_hits(geom, dist, normal_z, top_allowed, frame: Frame, xp):
    """(contacts, 2) booleans: contact i is a hit of the torso (column 0) or of a link (column
    1) on the obstacle box. Any touch of an ``over`` obstacle is a hit; on a platform (``up``,
    ``down``: ``top_allowed``, a scalar or one flag per contact) only a touch of its side is, as
    the top is ground to stand and land on. Feet never hit. Leading axes of ``dist`` and
    ``normal_z`` (envs, substeps) carry through; ``geom`` may lack them."""
    g0, g1 = geom[..., 0], geom[..., 1]
    box = frame.obstacle_geom
    other = xp.where(g0 == box, g1, g0)
    counts = (((g0 == box) | (g1 == box)) & (dist < CONTACT_DIST)
              & (xp.logical_not(top_allowed) | (xp.abs(normal_z) < SIDE_NORMAL_Z)))
    legs = xp.isin(other, frame.leg_geoms)
    return xp.stack([counts & (other == frame.torso_geom), counts & legs], axis=-1)


def hits(geom, dist, normal_z, top_allowed, frame: Frame, xp):
    """(..., 2) float flags of one env's contacts (the last axis of ``dist``): the torso hit, a
    link hit (:func:`contact_hits`)."""
    return xp.any(contact_hits(geom, dist, normal_z, top_allowed, frame, xp),
                  axis=-2).astype(xp.float32)


def snapshot_touching(qpos, qvel, touch, hit, frame: Frame, push=None) -> Snapshot:
    """The snapshot from the state, the flags of :func:`touching` (at the step's end) and those
    of :func:`hits` (the largest over the step's physics substeps, so a graze is not missed);
    ``push`` the step's mean :func:`push_excess` (None: 0, where the reward does not read it)."""
    n_feet = len(frame.foot_geoms)
    return Snapshot(
        pos=qpos[..., 0:3], quat=qpos[..., 3:7], lin_vel=qvel[..., 0:3], ang_vel=qvel[..., 3:6],
        q=qpos[..., frame.act_qadr], qd=qvel[..., frame.act_dadr], feet=touch[..., :n_feet],
        torso_ground=touch[..., n_feet], torso_obstacle=touch[..., n_feet + 1],
        torso_hit=hit[..., 0], leg_hit=hit[..., 1],
        push_excess=hit[..., 0] * 0 if push is None else push)


def resting_snapshot(qpos, qvel, frame: Frame, xp) -> Snapshot:
    """The snapshot of an episode's first state: at rest on its feet, every foot touches and
    nothing else does (both back ends start from it, before any contact is computed)."""
    batch = qpos.shape[:-1]
    zero = xp.zeros(batch, xp.float32)
    return Snapshot(pos=qpos[..., 0:3], quat=qpos[..., 3:7], lin_vel=qvel[..., 0:3],
                    ang_vel=qvel[..., 3:6], q=qpos[..., frame.act_qadr],
                    qd=qvel[..., frame.act_dadr],
                    feet=xp.ones((*batch, len(frame.foot_geoms)), xp.float32),
                    torso_ground=zero, torso_obstacle=zero, torso_hit=zero, leg_hit=zero,
                    push_excess=zero)


def up_z(quat, xp):
    """z component of the torso's up vector (1 upright, -1 upside down)."""
    return 1.0 - 2.0 * (quat[..., 1] ** 2 + quat[..., 2] ** 2)


def roll_pitch_yaw(quat, xp):
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    roll = xp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = xp.arcsin(xp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return xp.stack([roll, pitch, yaw], axis=-1)


def actuator_power(qvel, actuator_force, frame: Frame, xp):
    """|torque x joint speed| per actuator (W)."""
    return xp.abs(actuator_force * frame.gear * qvel[..., frame.act_dadr])


# --- stages ------------------------------------------------------------------------------------
TAKEOFF, SOARING, LANDING = 0, 1, 2
STAGES = ("takeoff", "soaring", "landing")


def next_stage(stage, snap: Snapshot, start_z, frame: Frame, xp):
    """Take-off until every foot has left the ground (and the torso has risen), soaring while
    nothing touches, landing from the first touch-down. Never goes back."""
    touching = (xp.sum(snap.feet, axis=-1) + snap.torso_ground + snap.torso_obstacle) > 0
    risen = snap.pos[..., 2] - start_z > frame.home_z + LIFT
    stage = xp.where((stage == TAKEOFF) & ~touching & risen, SOARING, stage)
    return xp.where((stage == SOARING) & touching, LANDING, stage)


# --- observation -------------------------------------------------------------------------------
OBS_SLOTS = (  # name, size, scale; the observation is the concatenation, each slot times scale
    ("position", 3, 1.0),  # torso - start point (x, y, z - start surface), m
    ("quat", 4, 1.0),  # torso orientation, w >= 0
    ("lin_vel", 3, 0.3),  # torso velocity, world frame, m/s
    ("ang_vel", 3, 0.1),  # torso angular velocity, body frame, rad/s
    ("joint_pos", 9, 1.0),  # actuated joint angles - home angles, rad
    ("joint_vel", 9, 0.05),  # actuated joint velocities, rad/s
    ("target", 3, 1.0),  # target - torso, world frame (or heading frame: target_frame), m
    ("obstacle_pos", 3, 1.0),  # obstacle box centre - torso, in the target's frame, m
    ("obstacle_size", 3, 1.0),  # obstacle box half sizes, m
    ("stage", 3, 1.0),  # one-hot take-off / soaring / landing
    ("prev_action", 9, 1.0),  # the previous action
    ("task_type", 4, 1.0),  # one-hot flat / over / down / up
    ("feet", 6, 1.0),  # foot contacts (fore 0-3, hind l, r)
)
OBS_SIZE = sum(size for _, size, _ in OBS_SLOTS)


def slot_start(name: str) -> int:
    """Index of the first entry of an observation slot (its x component, for a vector)."""
    names = [slot for slot, _, _ in OBS_SLOTS]
    return sum(size for _, size, _ in OBS_SLOTS[:names.index(name)])


def to_heading(vec, quat, xp):
    """A world vector in the torso's heading frame: turned about z by minus the torso's yaw (x
    along the way the robot faces, on the ground plane; z stays up)."""
    yaw = roll_pitch_yaw(quat, xp)[..., 2]
    c, s = xp.cos(yaw), xp.sin(yaw)
    return xp.stack([c * vec[..., 0] + s * vec[..., 1], -s * vec[..., 0] + c * vec[..., 1],
                     vec[..., 2]], axis=-1)


def observation(snap: Snapshot, frame: Frame, kind, start_pos, target_pos, box_pos, box_half,
                stage, prev_action, xp, target_frame: str = "world"):
    """The observation; ``target_frame`` "heading" gives the target and obstacle vectors in the
    torso's heading frame (:func:`to_heading`) instead of the world frame."""
    batch = snap.pos.shape[:-1]
    quat = snap.quat * xp.where(snap.quat[..., 0:1] < 0, -1.0, 1.0)
    target, box = target_pos - snap.pos, box_pos - snap.pos
    if target_frame == "heading":
        target, box = to_heading(target, quat, xp), to_heading(box, quat, xp)
    parts = {
        "position": snap.pos - start_pos, "quat": quat, "lin_vel": snap.lin_vel,
        "ang_vel": snap.ang_vel, "joint_pos": snap.q - frame.q_home, "joint_vel": snap.qd,
        "target": target, "obstacle_pos": box,
        "obstacle_size": box_half,
        "stage": (xp.arange(3) == xp.asarray(stage)[..., None]).astype(xp.float32),
        "prev_action": prev_action,
        "task_type": (xp.arange(4) == xp.asarray(kind)[..., None]).astype(xp.float32),
        "feet": snap.feet,
    }
    return xp.concatenate([xp.asarray(parts[name], dtype=xp.float32).reshape((*batch, size))
                           * scale for name, size, scale in OBS_SLOTS], axis=-1)


def feet_ground_force(geom, dist, frame_rows, efc_force, efc_address, friction, dim,
                      frame: Frame, xp):
    """The net force of the floor and the obstacle on the feet, world frame, N, from one env's
    contacts (the last axis of ``dist``; pyramidal friction cones of dimension 3, as the model
    has): each contact's pyramid forces decoded into its frame as ``mj_contactForce`` does, turned
    into the world frame, signed as the force on the foot (a contact's force acts on its second
    geom, along its normal from the first geom to the second)."""
    rows = xp.clip(efc_address[..., None] + xp.arange(4), 0, max(efc_force.shape[-1] - 1, 0))
    pyr = efc_force[..., rows]  # (..., contacts, 4); only the dimension-3 contacts' are used
    local = xp.stack([pyr.sum(-1), (pyr[..., 0] - pyr[..., 1]) * friction[..., 0],
                      (pyr[..., 2] - pyr[..., 3]) * friction[..., 1]], axis=-1)
    world = xp.einsum("...ci,...cij->...cj", local, frame_rows)  # rows: normal, tangents
    foot = (xp.any(pair_hits(geom, dist, frame, xp)[..., :len(frame.foot_geoms)], axis=-1)
            & (dim == 3) & (efc_address >= 0))
    sign = xp.where(xp.isin(geom[..., 1], frame.foot_geoms), 1.0, -1.0)
    return xp.sum(world * (foot * sign)[..., None], axis=-2)


def push_excess(force, mu, weight, xp):
    """How far the feet's net ground force ``force`` (..., 3) leaves the cone of friction ``mu``:
    its horizontal part beyond ``mu`` times its vertical part, in units of the robot's
    ``weight`` (N); 0 for a push that a floor of friction ``mu`` could hold without sliding."""
    horizontal = xp.sqrt(force[..., 0] ** 2 + force[..., 1] ** 2)
    return xp.maximum(horizontal - mu * xp.maximum(force[..., 2], 0.0), 0.0) / weight
