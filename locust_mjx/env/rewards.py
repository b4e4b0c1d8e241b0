"""The stage incentive mechanism (SIM): one small function per reward term.

Each returns the *unweighted* term (penalties are negative), per env of a leading batch axis where
there is one; :func:`weighted_terms` multiplies by
:class:`~locust_mjx.env.config.RewardWeights` and gates by stage. ``sim=False`` (JCA*) zeroes the SIM
terms (cooperation, posture, re-contraction) and keeps tracking and the terminal terms. The walking
task (``EnvConfig.mode`` 'walk') adds the terms of ``WALK_TERMS`` (docs/walking.md); the jump's
reward has none of them.
"""

from __future__ import annotations

from locust_mjx.env.config import SIM_TERMS, EnvConfig
from locust_mjx.env.features import LANDING, SOARING, TAKEOFF, Frame, Snapshot, up_z


def horizontal_distance(pos, target_pos, xp):
    return xp.sqrt(xp.sum((target_pos[..., :2] - pos[..., :2]) ** 2, axis=-1))


def track(snap: Snapshot, target_pos, cfg: EnvConfig, xp):
    """(a) Larger as the torso nears the target (horizontally): exp(-d / track_scale)."""
    return xp.exp(-horizontal_distance(snap.pos, target_pos, xp) / cfg.track_scale)


def cooperation(snap: Snapshot, cfg: EnvConfig, xp):
    """(b) -(mean |forelimb rate| / fore scale - |femur rate| / hind scale)^2: limbs push together."""
    fore = xp.mean(xp.abs(snap.qd[..., :8]), axis=-1) / cfg.fore_rate_scale
    hind = xp.abs(snap.qd[..., 8]) / cfg.hind_rate_scale
    return -((fore - hind) ** 2)


def posture(snap: Snapshot, xp):
    """(c) -(roll rate^2 + pitch rate^2 + yaw rate^2) / 100, body rates in rad/s."""
    return -xp.sum(snap.ang_vel**2, axis=-1) / 100.0


def recontract(snap: Snapshot, frame: Frame, xp):
    """(d) -(femur angle / full extension)^2: hind legs folded back in the air (0 = contracted)."""
    return -((snap.q[..., 8] / frame.femur_max) ** 2)


def settle(snap: Snapshot, target_pos, cfg: EnvConfig, xp):
    """exp(-landing error / settle_scale): the terminal bonus on settling, and the ``landing``
    term on every step after touch-down, whether or not the robot comes to rest (a stochastic
    policy seldom does)."""
    return xp.exp(-horizontal_distance(snap.pos, target_pos, xp) / cfg.settle_scale)


def bearing(snap: Snapshot, target_pos, cfg: EnvConfig, xp, cap: float = 1.0):
    """exp(-across / settle_scale) - 1, in (-1, 0]: ``across`` is how far beside the target the
    torso's horizontal flight line passes, d |tan(angle between velocity and target)|, d the
    horizontal distance to the target. A flight keeps its horizontal velocity, so this is the
    sideways miss it is committed to. Capped at ``cap`` metres; a velocity that does not head
    toward the target (a hop in place, a flight away from it) gets the cap, so that a vertical
    hop earns no better than a flight to the side."""
    to_target = target_pos[..., :2] - snap.pos[..., :2]
    vel = snap.lin_vel[..., :2]
    dist = xp.sqrt(xp.sum(to_target**2, axis=-1))
    unit = to_target / xp.maximum(dist, 1e-6)[..., None]
    ahead = xp.sum(unit * vel, axis=-1)
    aside = xp.abs(unit[..., 0] * vel[..., 1] - unit[..., 1] * vel[..., 0])
    heading = ahead > 1e-3
    across = xp.where(heading, dist * aside / xp.where(heading, ahead, 1.0), cap)
    return xp.exp(-xp.minimum(across, cap) / cfg.settle_scale) - 1.0


def flip(flipped, xp):
    return -flipped


def hit(snap: Snapshot, xp):
    """Per step in which the torso or a link hit the obstacle (or a platform's side)."""
    return -xp.maximum(snap.torso_hit, snap.leg_hit)


def energy(step_energy, xp):
    return -step_energy


def flight(snap: Snapshot, xp):
    return -(xp.sum(snap.feet, axis=-1) == 0).astype(xp.float32)


def progress(prev_dist, dist, xp):
    return prev_dist - dist


def pace(prev_dist, dist, cfg: EnvConfig, xp):
    """Walking: the step's progress toward the target over ``walk_speed * control_dt``, in
    [-1, 1]; the cap is what makes a tumble or a lunge no better than a walk."""
    return xp.clip((prev_dist - dist) / (cfg.walk_speed * cfg.control_dt), -1.0, 1.0)


def upright(snap: Snapshot, xp):
    """Walking: up-vector z - 1, 0 level, -(1 - cos tilt) tilted."""
    return up_z(snap.quat, xp) - 1.0


def body_height(snap: Snapshot, start_z, frame: Frame, cfg: EnvConfig, xp):
    """Walking: exp(-(dz / height_scale)^2) - 1, dz the torso's height above the start surface
    less its standing height in ``home``; bounded, so that a body on the floor costs the same
    wherever it lies and cannot outweigh the pace."""
    dz = snap.pos[..., 2] - start_z - frame.home_z
    return xp.exp(-((dz / cfg.height_scale) ** 2)) - 1.0


def swing_credit(air_steps, cfg: EnvConfig, xp):
    """Per foot, the credit of a touch-down after ``air_steps`` control steps in the air: 0 up to
    ``min_swing_s``, rising linearly to 1 at ``full_swing_s``."""
    air_s = air_steps * cfg.control_dt
    return xp.clip((air_s - cfg.min_swing_s) / (cfg.full_swing_s - cfg.min_swing_s), 0.0, 1.0)


def stride(snap: Snapshot, air_steps, pace_value, cfg: EnvConfig, xp):
    """Walking: the swing credit of every foot that touches down in this step (it was in the air
    for ``air_steps`` > 0 steps before), if some foot was on the ground in the step before (a
    landing from a hop is no step), times the pace clipped to [0, 1] (stepping in place earns
    nothing)."""
    landing = snap.feet * (air_steps > 0)
    supported = xp.any(air_steps == 0, axis=-1)
    credit = xp.sum(landing * swing_credit(air_steps, cfg, xp), axis=-1)
    return credit * supported * xp.clip(pace_value, 0.0, 1.0)


def weighted_terms(snap: Snapshot, stage, frame: Frame, cfg: EnvConfig, *, target_pos, start_z,
                   settled, flipped, step_energy, prev_dist, xp, air_steps=None) -> dict:
    """Every term, weighted and gated by stage, keyed ``reward/<name>``; in the walking task
    also those of ``WALK_TERMS``, which read ``air_steps`` (per foot, the control steps it has
    been in the air before this step: ``info['air_steps']``)."""
    w = cfg.weights
    dist = horizontal_distance(snap.pos, target_pos, xp)
    high = (snap.pos[..., 2] - start_z) > cfg.recontract_height
    in_air_or_after = (stage == SOARING) | (stage == LANDING)
    precision = settle(snap, target_pos, cfg, xp)
    raw = {
        "track": (w.track, track(snap, target_pos, cfg, xp)),
        "cooperation": (w.cooperation, cooperation(snap, cfg, xp) * (stage == TAKEOFF)),
        "posture": (w.posture, posture(snap, xp)),
        "recontract": (w.recontract, recontract(snap, frame, xp) * (in_air_or_after & high)),
        "settle": (w.settle, precision * settled),
        "landing": (w.landing, precision * (stage == LANDING)),
        "traction": (w.traction, -snap.push_excess * (stage == TAKEOFF)),
        "bearing": (w.bearing, bearing(snap, target_pos, cfg, xp) * (stage == SOARING)),
        "flip": (w.flip, flip(flipped, xp)),
        "hit": (w.hit, hit(snap, xp)),
        "energy": (w.energy, energy(step_energy, xp)),
        "flight": (w.flight, flight(snap, xp)),
        "progress": (w.progress, progress(prev_dist, dist, xp)),
    }
    if cfg.mode == "walk":
        if air_steps is None:
            raise ValueError("the walking task's reward needs air_steps (info['air_steps'])")
        step_pace = pace(prev_dist, dist, cfg, xp)
        raw |= {
            "pace": (w.pace, step_pace),
            "upright": (w.upright, upright(snap, xp)),
            "body_height": (w.body_height, body_height(snap, start_z, frame, cfg, xp)),
            "stride": (w.stride, stride(snap, air_steps, step_pace, cfg, xp)),
        }
    return {f"reward/{name}": (0.0 if (name in SIM_TERMS and not cfg.sim) else weight) * value
            for name, (weight, value) in raw.items()}
