"""Aim correction: the target a policy is shown, moved along x (and, if fitted, across) so that
its jumps land on the real one; the ``aim.json`` file that holds the shifts, and applying them.

A goal-conditioned policy that lands 3 cm short at 60 cm lands on target when shown a target a
little further. :mod:`locust_mjx.evaluate.aim_fit` measures that shift per task type and
distance; eval.py ``--aim`` applies it. Between fitted distances a shift is interpolated
linearly; beyond the ends it is held constant. The shifts are fitted with the default obstacle
(:class:`FixedTask`), the target straight ahead, and applied at any height and sideways offset.

A fitted ``yaw_gain`` adds a sideways shift that depends on the start: ``yaw_gain x start yaw x
distance``, the start yaw read from the episode's first observation (what a robot's IMU gives
before the jump), or with ``yaw_after_hold`` from the first observation the policy acts on,
after the start's hold (which turns the start too: docs/eval.md). A policy that corrects only
part of a turned start's heading lands to that side in proportion to yaw x distance; showing it
a target moved the other way takes that out.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from locust_mjx.env import features as F
from locust_mjx.env.tasks import FixedTask

FORMAT = "locust-mjx-aim/4"
# /1: along x only, before the sideways shift existed; /2: before the start yaw's shift; /3:
# the start yaw read at the reset only
FORMATS = ("locust-mjx-aim/1", "locust-mjx-aim/2", "locust-mjx-aim/3", FORMAT)
AIM_NAME = "aim.json"
# the x and y components of the observation's "target - torso" slot, and that slot's scale
TARGET_X = F.slot_start("target")
TARGET_Y = TARGET_X + 1
TARGET_SCALE = next(scale for name, _, scale in F.OBS_SLOTS if name == "target")
QUAT = F.slot_start("quat")


def start_yaw(obs: np.ndarray) -> float:
    """The torso's yaw (rad, + to the left) in an observation (its quaternion slot)."""
    return float(F.roll_pitch_yaw(np.asarray(obs, float)[..., QUAT:QUAT + 4], np)[..., 2])


class AimError(ValueError):
    """An aim file that cannot be used; the message names the file and the problem."""


def shift_target(obs, dx, dy=0.0):
    """Observations (one or a batch, numpy or jax) with the target moved ``dx`` m along x and
    ``dy`` m across."""
    if isinstance(obs, np.ndarray):
        out = obs.copy()
        out[..., TARGET_X] += dx * TARGET_SCALE
        out[..., TARGET_Y] += dy * TARGET_SCALE
        return out
    return obs.at[..., TARGET_X].add(dx * TARGET_SCALE).at[..., TARGET_Y].add(dy * TARGET_SCALE)


@dataclass(frozen=True)
class Aim:
    """Shifts along x (m) per task type, at increasing distances (m), and optionally across."""

    distances: dict[str, tuple[float, ...]]
    offsets: dict[str, tuple[float, ...]]
    fitted: dict = field(default_factory=dict)
    """how the shifts were measured: simulator, seeds, rounds, every round's misses, the
    obstacle they were fitted with"""
    across: dict[str, tuple[float, ...]] = field(default_factory=dict)
    """sideways shifts (m, +y to the robot's left) at the same distances; empty: none"""
    yaw_gain: float = 0.0
    """a further sideways shift of ``yaw_gain x start yaw (rad) x task distance (m)``, every
    type alike (0: none)"""
    yaw_after_hold: bool = False
    """the start yaw of ``yaw_gain`` read where the policy first acts, after the start's hold,
    instead of at the reset (files before format /4: at the reset)"""

    def __post_init__(self):
        if set(self.distances) != set(self.offsets) or not self.distances:
            raise AimError("aim: distances and offsets must name the same, non-empty, task types")
        for kind, d in self.distances.items():
            o = self.offsets[kind]
            if len(d) != len(o) or not d:
                raise AimError(f"aim: {kind} has {len(d)} distances and {len(o)} offsets")
            if np.any(np.diff(d) <= 0):
                raise AimError(f"aim: {kind} distances {list(d)} do not increase")
            if not all(math.isfinite(x) for x in (*d, *o)):
                raise AimError(f"aim: {kind} has a value that is not finite")
        if self.across:
            if set(self.across) != set(self.distances):
                raise AimError(f"aim: sideways shifts for {sorted(self.across)}, distances for "
                               f"{sorted(self.distances)}: they must name the same task types")
            for kind, a in self.across.items():
                if len(a) != len(self.distances[kind]):
                    raise AimError(f"aim: {kind} has {len(self.distances[kind])} distances and "
                                   f"{len(a)} sideways shifts")
                if not all(math.isfinite(x) for x in a):
                    raise AimError(f"aim: {kind} has a sideways shift that is not finite")
        if not math.isfinite(self.yaw_gain):
            raise AimError(f"aim: yaw_gain {self.yaw_gain} is not finite")

    def offset(self, task: FixedTask) -> float:
        """The shift for a task: interpolated in distance, held constant beyond the fitted ones."""
        if task.kind not in self.distances:
            raise AimError(f"aim: fitted for {sorted(self.distances)}, not for {task.kind!r} "
                           "tasks: fit it for them too (python -m locust_mjx.evaluate.aim_fit --types ...)")
        return float(np.interp(task.distance, self.distances[task.kind], self.offsets[task.kind]))

    def shift(self, task: FixedTask) -> tuple[float, float]:
        """(along x, across) for a task, each interpolated as :meth:`offset`; across is 0
        where none was fitted."""
        dx = self.offset(task)
        if not self.across:
            return dx, 0.0
        return dx, float(np.interp(task.distance, self.distances[task.kind], self.across[task.kind]))

    def cpu_seeds(self) -> range:
        """The CPU twin's episode seeds the shifts were fitted on (empty for an MJX fit): an
        evaluation on any of them measures the fit's own episodes."""
        f = self.fitted
        if f.get("simulator") != "cpu" or not all(k in f for k in ("seed", "seeds", "rounds")):
            return range(0)
        rounds = int(f["rounds"]) + int(f.get("yaw_rounds", 0))
        return range(int(f["seed"]), int(f["seed"]) + int(f["seeds"]) * rounds)

    def to_json(self) -> dict:
        def entry(k):
            across = {"across_m": list(self.across[k])} if self.across else {}
            return {"distance_m": list(self.distances[k]), "offset_m": list(self.offsets[k]),
                    **across}

        return {"format": FORMAT, "fitted": self.fitted, "yaw_gain": self.yaw_gain,
                "yaw_after_hold": self.yaw_after_hold,
                "types": {k: entry(k) for k in self.distances}}

    @classmethod
    def load(cls, path: Path) -> Aim:
        path = Path(path)
        if not path.is_file():
            raise AimError(f"{path} is missing: fit one with python -m locust_mjx.evaluate.aim_fit")
        try:
            data = json.loads(path.read_text())
            if data.get("format") not in FORMATS:
                raise ValueError(f"format {data.get('format')!r}, expected one of {FORMATS}")
            types = data["types"]
            return cls({k: tuple(map(float, v["distance_m"])) for k, v in types.items()},
                       {k: tuple(map(float, v["offset_m"])) for k, v in types.items()},
                       data.get("fitted", {}),
                       {k: tuple(map(float, v["across_m"])) for k, v in types.items()
                        if "across_m" in v and data["format"] != FORMATS[0]},
                       float(data.get("yaw_gain", 0.0)) if data["format"] in FORMATS[2:] else 0.0,
                       bool(data.get("yaw_after_hold", False)) if data["format"] == FORMAT
                       else False)
        except KeyError as err:
            raise AimError(f"{path} is not a usable aim file: it has no {err} entry") from err
        except (ValueError, TypeError, AttributeError) as err:  # AimError is a ValueError
            raise AimError(f"{path} is not a usable aim file: {err}") from err
