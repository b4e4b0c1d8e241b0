"""Jump (and walking) metrics from a recorded trajectory: pure functions of NumPy arrays.

A trajectory is sampled once per control step: ``t`` (s), torso ``pos`` (T, 3), ``rpy`` (T, 3)
roll/pitch/yaw (rad), ``stage`` (T,), ``energy`` (T,) J per step, ``obstacle_hit`` (T,), and
optionally ``torso_hit``, ``leg_hit`` and ``nonfinite`` (T,).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from locust_mjx.env.features import LANDING, SOARING

SUCCESS_ERROR = 0.03  # landing error below 3% of the target distance
TARGET_MAX_ERROR = 0.03  # m: the accuracy target also asks every landing under 3 cm
FLIP_ANGLE = np.pi / 2  # |roll| or |pitch| past 90 degrees is a flip


@dataclass(frozen=True)
class JumpMetrics:
    target_x: float
    target_y: float
    landing_x: float  # torso x where the body comes to rest (the last sample)
    landing_y: float
    error_cm: float  # horizontal distance from the rest point to the target
    error_pct: float  # of the task's nominal target distance
    max_roll_deg: float
    max_pitch_deg: float
    flipped: bool
    obstacle_hit: bool  # the torso or a link hit the obstacle (torso_hit or leg_hit)
    takeoff_s: float  # time all feet left the ground (nan: never)
    flight_s: float  # soaring duration (nan: never airborne)
    touchdown_s: float  # time of the first touch-down after the flight (nan: never)
    peak_height: float  # highest torso height above the start surface, m
    energy_j: float
    travelled_m: float  # start to rest, horizontally
    energy_per_10cm_j: float
    success: bool
    torso_hit: bool = False  # the torso touched the obstacle or a platform's side
    leg_hit: bool = False  # a link other than a foot did
    diverged: bool = False  # the physics went non-finite; the episode ended there, a failure
    touchdown_x: float = float("nan")  # torso at the first touch-down after the flight (nan: none)
    touchdown_y: float = float("nan")
    touchdown_error_cm: float = float("nan")  # from the touch-down point to the target

    def to_dict(self) -> dict:
        return asdict(self)


def at_target(mean_error_fraction, max_error_m, flips, hits=0):
    """The accuracy target of a task, from its episodes: mean landing error under 3% of the
    distance, every landing under 3 cm, no flip, no torso hit (scalars or arrays, one per task)."""
    return ((np.asarray(mean_error_fraction) < SUCCESS_ERROR)
            & (np.asarray(max_error_m) < TARGET_MAX_ERROR) & (np.asarray(flips) == 0)
            & (np.asarray(hits) == 0))


def tasks_at_target(error_m, flipped, distances) -> tuple[np.ndarray, np.ndarray]:
    """Per task, from its episodes (rows of ``error_m`` and ``flipped``, one row a task of target
    distance ``distances[i]``, all in m): the mean landing error, and :func:`at_target`."""
    error_m, flipped = np.asarray(error_m), np.asarray(flipped)
    mean = error_m.mean(axis=1)
    return mean, at_target(mean / np.asarray(distances), error_m.max(axis=1), flipped.sum(axis=1))


def first_time(t: np.ndarray, mask: np.ndarray) -> float:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else float("nan")


def landing_error(rest_xy, target_xy) -> float:
    return float(np.linalg.norm(np.asarray(rest_xy) - np.asarray(target_xy)))


def flipped(rpy: np.ndarray) -> bool:
    return bool(np.max(np.abs(rpy[:, 0])) > FLIP_ANGLE or np.max(np.abs(rpy[:, 1])) > FLIP_ANGLE)


def energy_per_10cm(energy_j: float, travelled_m: float) -> float:
    return energy_j / (travelled_m / 0.1) if travelled_m > 1e-6 else float("nan")


def jump_metrics(t, pos, rpy, stage, energy, obstacle_hit, target, start, start_z,
                 env_flipped=None, *, torso_hit=None, leg_hit=None, nonfinite=None,
                 distance=None) -> JumpMetrics:
    """Every per-episode metric of eval.py (docs/eval.md defines each). ``env_flipped``: the
    environment's per-step flip flag; an episode that it ended as a flip counts as one even
    though it stopped before roll or pitch passed 90 degrees. ``torso_hit``, ``leg_hit`` and
    ``nonfinite``: per-step flags (``obstacle_hit`` is their union); ``distance``: the task's
    nominal target distance, which error_pct and success are taken against (default: from the
    noisy start to the target)."""
    t, pos, rpy, stage = (np.asarray(x, float) for x in (t, pos, rpy, stage))
    target, start = np.asarray(target, float), np.asarray(start, float)
    if distance is None:
        distance = float(np.linalg.norm(target[:2] - start[:2]))
    error = landing_error(pos[-1, :2], target[:2])
    takeoff = first_time(t, stage >= SOARING)
    touchdown = first_time(t, stage >= LANDING)
    down = np.flatnonzero(stage >= LANDING)
    down_xy = pos[down[0], :2] if down.size else np.full(2, np.nan)
    travelled = float(np.linalg.norm(pos[-1, :2] - start[:2]))
    total = float(np.sum(energy))
    flip = flipped(rpy) or (env_flipped is not None and bool(np.any(np.asarray(env_flipped) > 0)))
    torso, leg, diverged = (x is not None and bool(np.any(np.asarray(x) > 0))
                            for x in (torso_hit, leg_hit, nonfinite))
    hit = bool(np.any(np.asarray(obstacle_hit) > 0)) or torso or leg
    return JumpMetrics(
        target_x=float(target[0]), target_y=float(target[1]), landing_x=float(pos[-1, 0]),
        landing_y=float(pos[-1, 1]),
        error_cm=100 * error, error_pct=100 * error / distance,
        max_roll_deg=float(np.degrees(np.max(np.abs(rpy[:, 0])))),
        max_pitch_deg=float(np.degrees(np.max(np.abs(rpy[:, 1])))), flipped=flip,
        obstacle_hit=hit, takeoff_s=takeoff, flight_s=touchdown - takeoff, touchdown_s=touchdown,
        peak_height=float(np.max(pos[:, 2]) - start_z), energy_j=total, travelled_m=travelled,
        energy_per_10cm_j=energy_per_10cm(total, travelled),
        success=bool(error < SUCCESS_ERROR * distance and not flip and not hit and not diverged),
        torso_hit=torso, leg_hit=leg, diverged=diverged, touchdown_x=float(down_xy[0]),
        touchdown_y=float(down_xy[1]),
        touchdown_error_cm=100 * landing_error(down_xy, target[:2]))


# --- walking -------------------------------------------------------------------------------------
# A walk (docs/walking.md) reaches the target without flipping, a foot always on the ground, the
# body near its standing height, and the feet taking turns.
WALK_REACH_M = 0.05  # m: ends this close to the target (the walking task's settle radius)
WALK_MIN_SUPPORT = 0.98  # of the steps with at least one foot on the ground
WALK_MIN_HEIGHT = 0.6  # the torso's lowest height, of its standing height
WALK_MIN_ALTERNATIONS = 4  # touch-downs that change which feet land (a gait, not a shuffle)


@dataclass(frozen=True)
class WalkMetrics:
    error_cm: float  # horizontal distance from the last sample to the target
    travelled_m: float  # start to the last sample, horizontally
    flipped: bool
    max_roll_deg: float
    max_pitch_deg: float
    mean_height: float  # torso height above the start surface, of the standing height: mean
    min_height: float  # and lowest
    support: float  # fraction of the steps with at least one foot on the ground
    touchdowns: int  # feet that touched down, each counted
    alternations: int  # :func:`touchdown_alternations`
    energy_j: float
    energy_per_10cm_j: float
    walked: bool  # :func:`walked`
    diverged: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


def _feet(feet) -> np.ndarray:
    feet = np.asarray(feet) > 0
    if feet.ndim != 2 or feet.shape[0] == 0:
        raise ValueError(f"feet must be (steps, feet) contact flags, got shape {feet.shape}")
    return feet


def touchdown_flags(feet) -> np.ndarray:
    """(T, feet) booleans: the foot touches in step t and did not in the step before (an episode
    starts at rest on every foot)."""
    feet = _feet(feet)
    before = np.vstack([np.ones((1, feet.shape[1]), bool), feet[:-1]])
    return feet & ~before


def support_fraction(feet) -> float:
    """The fraction of steps with at least one foot on the ground."""
    return float(np.mean(np.any(_feet(feet), axis=1)))


def touchdown_alternations(feet) -> int:
    """Touch-downs made from support (some foot on the ground the step before) whose set of
    landing feet differs from that of the previous such touch-down: feet taking turns count, one
    foot tapping and landings from a hop do not."""
    feet = _feet(feet)
    down = touchdown_flags(feet)
    supported = np.r_[True, np.any(feet[:-1], axis=1)]
    count, last = 0, None
    for t in np.flatnonzero(np.any(down, axis=1) & supported):
        landing = tuple(np.flatnonzero(down[t]))
        if last is not None and landing != last:
            count += 1
        last = landing
    return count


def height_ratio(z, start_z: float, stand_z: float) -> np.ndarray:
    """Torso height above the start surface over its standing height ``stand_z`` (m)."""
    if not stand_z > 0:
        raise ValueError(f"standing height {stand_z} m must be positive")
    return (np.asarray(z, float) - start_z) / stand_z


def walked(error_m, flip, support, min_height, alternations) -> bool:
    """The walking verdict of one episode (thresholds ``WALK_*`` above)."""
    return bool(error_m < WALK_REACH_M and not flip and support >= WALK_MIN_SUPPORT
                and min_height >= WALK_MIN_HEIGHT and alternations >= WALK_MIN_ALTERNATIONS)


def walk_metrics(pos, rpy, feet, energy, target, start, start_z: float, stand_z: float,
                 env_flipped=None, nonfinite=None) -> WalkMetrics:
    """Every walking metric of one episode from its per-step samples: torso ``pos`` (T, 3),
    ``rpy`` (T, 3), foot contacts ``feet`` (T, 6), ``energy`` (T,) J; ``stand_z`` the torso's
    standing height above the ground (m). ``env_flipped`` and ``nonfinite`` as for
    :func:`jump_metrics`."""
    pos, rpy = np.asarray(pos, float), np.asarray(rpy, float)
    feet = _feet(feet)
    if not len(pos) == len(rpy) == len(feet) == len(np.asarray(energy)):
        raise ValueError(f"pos, rpy, feet and energy must have one row per step, got "
                         f"{len(pos)}, {len(rpy)}, {len(feet)}, {len(np.asarray(energy))}")
    target, start = np.asarray(target, float), np.asarray(start, float)
    error = landing_error(pos[-1, :2], target[:2])
    travelled = float(np.linalg.norm(pos[-1, :2] - start[:2]))
    flip = flipped(rpy) or (env_flipped is not None and bool(np.any(np.asarray(env_flipped) > 0)))
    diverged = nonfinite is not None and bool(np.any(np.asarray(nonfinite) > 0))
    ratio = height_ratio(pos[:, 2], start_z, stand_z)
    support, alternations = support_fraction(feet), touchdown_alternations(feet)
    total = float(np.sum(energy))
    return WalkMetrics(
        error_cm=100 * error, travelled_m=travelled, flipped=flip,
        max_roll_deg=float(np.degrees(np.max(np.abs(rpy[:, 0])))),
        max_pitch_deg=float(np.degrees(np.max(np.abs(rpy[:, 1])))),
        mean_height=float(ratio.mean()), min_height=float(ratio.min()), support=support,
        touchdowns=int(touchdown_flags(feet).sum()), alternations=alternations, energy_j=total,
        energy_per_10cm_j=energy_per_10cm(total, travelled),
        walked=walked(error, flip or diverged, support, float(ratio.min()), alternations),
        diverged=diverged)
