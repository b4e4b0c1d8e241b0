"""The stage incentive mechanism (SIM): one small function per reward term.

Each returns the *unweighted* term (penalties are negative), per env of a leading batch axis where
there is one; :func:`weighted_terms` multiplies by
:class:`~locust_mjx.env.config.RewardWeights` and gates by stage. ``sim=False`` (JCA*) zeroes the SIM
terms (cooperation, posture, re-contraction) and keeps tracking and the terminal terms.
"""

from __future__ import annotations

from locust_mjx.env.config import SIM_TERMS, EnvConfig
from locust_mjx.env.features import LANDING, SOARING, TAKEOFF, Frame, Snapshot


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
    """Terminal bonus on settling: exp(-landing error / settle_scale)."""
    return xp.exp(-horizontal_distance(snap.pos, target_pos, xp) / cfg.settle_scale)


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


def weighted_terms(snap: Snapshot, stage, frame: Frame, cfg: EnvConfig, *, target_pos, start_z,
                   settled, flipped, step_energy, prev_dist, xp) -> dict:
    """Every term, weighted and gated by stage, keyed ``reward/<name>``."""
    w = cfg.weights
    dist = horizontal_distance(snap.pos, target_pos, xp)
    high = (snap.pos[..., 2] - start_z) > cfg.recontract_height
    in_air_or_after = (stage == SOARING) | (stage == LANDING)
    raw = {
        "track": (w.track, track(snap, target_pos, cfg, xp)),
        "cooperation": (w.cooperation, cooperation(snap, cfg, xp) * (stage == TAKEOFF)),
        "posture": (w.posture, posture(snap, xp)),
        "recontract": (w.recontract, recontract(snap, frame, xp) * (in_air_or_after & high)),
        "settle": (w.settle, settle(snap, target_pos, cfg, xp) * settled),
        "flip": (w.flip, flip(flipped, xp)),
        "hit": (w.hit, hit(snap, xp)),
        "energy": (w.energy, energy(step_energy, xp)),
        "flight": (w.flight, flight(snap, xp)),
        "progress": (w.progress, progress(prev_dist, dist, xp)),
    }
    return {f"reward/{name}": (0.0 if (name in SIM_TERMS and not cfg.sim) else weight) * value
            for name, (weight, value) in raw.items()}
