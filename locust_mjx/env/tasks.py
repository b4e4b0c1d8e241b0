"""Tasks: which jump to make. Sampled per episode on device, or fixed for evaluation.

A task is a type (``flat``, ``over``, ``down``, ``up``; see :mod:`locust_mjx.env.scene`), a target
distance along x from the robot's start, and the obstacle's height, depth (along x) and position
(``obstacle_x``: the box centre for ``over``, the platform's near edge for ``up``; unused for
``flat`` and ``down``), and the target's sideways offset (``lateral``, along y; 0 by default, the
target straight ahead).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
from flax import struct

from locust_mjx.env.scene import PLATFORM_LENGTH, TASK_TYPES

CLEARANCE = 0.05  # an obstacle ends at least this far before the target
MAX_LATERAL = 0.2  # m: a sideways target stays well on the 0.6 m wide obstacle / platform
ROBOT_FRONT = 0.08  # and starts beyond the robot's front feet
# the evaluation grid's layout, as published: the over obstacle centred 20 cm ahead of the
# robot's centre, the up platform's near edge 30 cm ahead
GRID_OBSTACLE_X = {"over": 0.2, "up": 0.3, "down": 0.2, "flat": 0.2}


@struct.dataclass
class Task:
    """One task; each field a scalar (or a batch) JAX array."""

    kind: jax.Array  # int index into TASK_TYPES
    distance: jax.Array
    height: jax.Array
    depth: jax.Array
    obstacle_x: jax.Array
    lateral: jax.Array  # target y, m


@dataclass(frozen=True)
class TaskRanges:
    """Ranges that episodes are sampled from (metres)."""

    types: tuple[str, ...] = ("over", "down", "up", "flat")
    """task types to sample, uniformly"""
    distance: tuple[float, float] = (0.35, 0.75)
    """target distance along x from the start"""
    height: tuple[float, float] = (0.02, 0.12)
    """obstacle / platform height"""
    depth: tuple[float, float] = (0.04, 0.40)
    """depth of an ``over`` obstacle along x"""
    obstacle_x: tuple[float, float] = (0.15, 0.45)
    """``over``: obstacle centre; ``up``: platform near edge"""
    lateral: tuple[float, float] = (0.0, 0.0)
    """target offset along y (sideways); (0, 0): always straight ahead"""

    def __post_init__(self):
        bad = [t for t in self.types if t not in TASK_TYPES]
        if bad or not self.types:
            raise ValueError(f"TaskRanges.types: unknown task type(s) {bad or list(self.types)}; "
                             f"choose from {TASK_TYPES}")
        for name, limits in (("distance", (0.1, 1.5)), ("height", (0.0, 0.2)),
                             ("depth", (0.01, 1.0)), ("obstacle_x", (0.1, 1.0)),
                             ("lateral", (-MAX_LATERAL, MAX_LATERAL))):
            lo, hi = getattr(self, name)
            if not limits[0] <= lo <= hi <= limits[1]:
                raise ValueError(f"TaskRanges.{name} = {(lo, hi)} must satisfy "
                                 f"{limits[0]} <= low <= high <= {limits[1]}")
        if self.obstacle_x[0] + CLEARANCE > self.distance[1]:
            raise ValueError(f"TaskRanges: obstacle_x {self.obstacle_x} leaves no room before the "
                             f"farthest target {self.distance[1]}")


@dataclass(frozen=True)
class FixedTask:
    """A task given by hand (evaluation); validated like a sample."""

    kind: str = "over"
    distance: float = 0.5
    height: float = 0.06
    depth: float = 0.06
    obstacle_x: float = field(default=0.2)
    lateral: float = 0.0

    def __post_init__(self):
        if self.kind not in TASK_TYPES:
            raise ValueError(f"unknown task type {self.kind!r}; choose from {TASK_TYPES}")
        if not 0.1 <= self.distance <= 1.5:
            raise ValueError(f"task distance {self.distance} m is outside 0.1-1.5 m")
        if not 0.0 <= self.height <= 0.2:
            raise ValueError(f"task height {self.height} m is outside 0-0.2 m")
        if not -MAX_LATERAL <= self.lateral <= MAX_LATERAL:
            raise ValueError(f"task lateral offset {self.lateral} m is outside +-{MAX_LATERAL} m")
        if self.kind == "over":
            if not 0.01 <= self.depth <= 1.0:
                raise ValueError(f"task depth {self.depth} m is outside 0.01-1.0 m")
            if self.obstacle_x - self.depth / 2 < ROBOT_FRONT:
                raise ValueError(f"obstacle starting at x = {self.obstacle_x - self.depth / 2:.3f} m "
                                 f"overlaps the robot (must start beyond {ROBOT_FRONT} m)")
            if self.obstacle_x + self.depth / 2 > self.distance - CLEARANCE:
                raise ValueError(f"obstacle ending at x = {self.obstacle_x + self.depth / 2:.3f} m "
                                 f"is not before the target at {self.distance} m")
        if self.kind == "up":
            if not ROBOT_FRONT <= self.obstacle_x <= self.distance - CLEARANCE:
                raise ValueError(f"platform edge at {self.obstacle_x} m must lie between "
                                 f"{ROBOT_FRONT} m and the target at {self.distance} m")
            if self.distance > self.obstacle_x + PLATFORM_LENGTH - CLEARANCE:
                raise ValueError(f"target at {self.distance} m is beyond the platform's end")

    def to_task(self) -> Task:
        return Task(kind=jnp.int32(TASK_TYPES.index(self.kind)), distance=jnp.float32(self.distance),
                    height=jnp.float32(self.height), depth=jnp.float32(self.depth),
                    obstacle_x=jnp.float32(self.obstacle_x), lateral=jnp.float32(self.lateral))


LATERAL_FOLD = 5  # sample_task's fold-in number for the sideways offset


def sample_task(key: jax.Array, ranges: TaskRanges) -> Task:
    """A random task within ``ranges``, with the obstacle kept between robot and target."""
    k_type, k_dist, k_h, k_d, k_x = jax.random.split(key, 5)
    type_ids = jnp.array([TASK_TYPES.index(t) for t in ranges.types], dtype=jnp.int32)
    kind = jax.random.choice(k_type, type_ids)
    distance = jax.random.uniform(k_dist, (), minval=ranges.distance[0], maxval=ranges.distance[1])
    height = jax.random.uniform(k_h, (), minval=ranges.height[0], maxval=ranges.height[1])
    # the obstacle must fit between the robot and the target: shrink depth, then place it
    room = distance - CLEARANCE - ROBOT_FRONT
    depth = jnp.minimum(jax.random.uniform(k_d, (), minval=ranges.depth[0], maxval=ranges.depth[1]),
                        room)
    x_lo = jnp.maximum(ranges.obstacle_x[0], ROBOT_FRONT + depth / 2)
    x_hi = jnp.minimum(ranges.obstacle_x[1], distance - CLEARANCE - depth / 2)
    u = jax.random.uniform(k_x)
    centre = x_lo + u * jnp.maximum(x_hi - x_lo, 0.0)
    edge = jnp.clip(ranges.obstacle_x[0] + u * (ranges.obstacle_x[1] - ranges.obstacle_x[0]),
                    ROBOT_FRONT, distance - CLEARANCE)
    obstacle_x = jnp.where(kind == TASK_TYPES.index("up"), edge, centre)
    # The sideways offset from a key of its own, not a sixth split key: the other fields are
    # drawn from the 5-way split as before the offset existed, so that the runs trained since
    # keep their tasks and numbers (a kept random-draw scheme, not a format to version).
    # fold_in(key, i) can equal a split key of index i: if the split above grows past 5 keys,
    # raise LATERAL_FOLD past it.
    lateral = jax.random.uniform(jax.random.fold_in(key, LATERAL_FOLD), (),
                                 minval=ranges.lateral[0], maxval=ranges.lateral[1])
    return Task(kind=kind, distance=distance, height=height, depth=depth, obstacle_x=obstacle_x,
                lateral=lateral)
