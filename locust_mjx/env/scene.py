"""The task scene: one compiled model for every task, and task parameters -> model/data fields.

A task places one mocap box (``obstacle``) and the ``target`` marker:

* ``flat``: no obstacle (the box is parked under the floor);
* ``over``: a box of ``height`` and ``depth`` (along x) centred ``obstacle_x`` ahead;
* ``down``: the robot starts on a platform of ``height`` whose front edge is ``DOWN_EDGE_X``
  ahead of the robot's centre, just in front of its front feet, and which reaches
  ``PLATFORM_LENGTH`` behind it. (With the edge under the centre, as first specified, the front
  feet stand on air and the robot tips over the edge within 0.3 s: its centre of mass is
  outside the hind and middle feet's support.)
* ``up``: a platform of ``height`` whose near edge is ``obstacle_x`` ahead (default 0.3 m) and
  which runs ``PLATFORM_LENGTH`` forward, so it holds every target.

The same :func:`layout` serves NumPy (CPU MuJoCo) and JAX (MJX, under ``vmap``): it only uses
array operators and ``where``, selected through the ``xp`` argument.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from flax import struct

from locust_mjx import constants as C

TASK_TYPES = ("flat", "over", "down", "up")
FLAT, OVER, DOWN, UP = range(4)
PLATFORM_LENGTH = 0.9
DOWN_EDGE_X = 0.06  # front feet are at x = 0.04 in home
OBSTACLE_HALF_WIDTH = 0.3  # along y: wide enough that the robot cannot go round it
PARKED_Z = -1.0  # where the box waits, under the floor, when the task has none


@struct.dataclass
class Layout:
    """Scene fields for one task (arrays of NumPy or JAX, batched or not)."""

    box_pos: Any  # (3,) centre of the obstacle box, world frame
    box_half: Any  # (3,) half sizes
    target_pos: Any  # (3,) target marker on the surface at the target
    start_z: Any  # () height of the surface the robot starts on


def load_model(path=C.SCENE_XML, max_contacts: int | None = None) -> mujoco.MjModel:
    """The scene model (robot, floor, obstacle, target); ``max_contacts`` sets the model's
    ``max_contact_points`` numeric, which MJX's JAX collision reads (EnvConfig.max_contacts)
    and CPU MuJoCo ignores."""
    if max_contacts is None:
        return mujoco.MjModel.from_xml_path(str(path))
    spec = mujoco.MjSpec.from_file(str(path))
    numeric = spec.numeric(C.MAX_CONTACTS_NUMERIC) or spec.add_numeric(name=C.MAX_CONTACTS_NUMERIC)
    numeric.data = [float(max_contacts)]
    return spec.compile()


def max_box_half(model: mujoco.MjModel) -> np.ndarray:
    """The compiled (largest allowed) half sizes of the obstacle box."""
    return model.geom_size[model.geom(C.OBSTACLE_GEOM).id].copy()


def layout(task_type, distance, height, depth, obstacle_x, lateral=0.0, xp=np) -> Layout:
    """Scene fields for a task; ``task_type`` is an index into :data:`TASK_TYPES`; ``lateral``
    moves the target sideways (y)."""
    zero = xp.zeros_like(xp.asarray(distance, dtype=float))
    is_ = {k: task_type == i for i, k in enumerate(TASK_TYPES)}
    # box centre x and length along x, per type
    length = xp.where(is_["over"], depth, PLATFORM_LENGTH)
    cx = xp.where(is_["over"], obstacle_x,
                  xp.where(is_["down"], DOWN_EDGE_X - PLATFORM_LENGTH / 2, obstacle_x + PLATFORM_LENGTH / 2))
    has_box = xp.logical_not(is_["flat"])
    cz = xp.where(has_box, height / 2, PARKED_Z)
    half_z = xp.where(has_box, height / 2, 0.05)
    box_pos = xp.stack([cx, zero, cz], axis=-1)
    box_half = xp.stack([length / 2, zero + OBSTACLE_HALF_WIDTH, half_z], axis=-1)
    target_z = xp.where(is_["up"], height, zero)
    target_pos = xp.stack([distance + zero, lateral + zero, target_z], axis=-1)
    start_z = xp.where(is_["down"], height, zero)
    return Layout(box_pos, box_half, target_pos, start_z)


def apply_layout_cpu(model: mujoco.MjModel, data: mujoco.MjData, lay: Layout,
                     box_limit: np.ndarray) -> None:
    """Write a layout into a CPU model/data pair (the model is changed in place).

    ``box_limit`` is :func:`max_box_half` of the model as compiled, read before any change.
    """
    half = np.asarray(lay.box_half, dtype=float)
    check_box_fits(half, box_limit)
    model.geom_size[model.geom(C.OBSTACLE_GEOM).id] = half
    data.mocap_pos[model.body(C.OBSTACLE_BODY).mocapid[0]] = np.asarray(lay.box_pos)
    data.mocap_pos[model.body(C.TARGET_BODY).mocapid[0]] = np.asarray(lay.target_pos)


def check_box_fits(half: np.ndarray, limit: np.ndarray) -> None:
    """Raise if a box is larger than the compiled one (collision culling would miss it)."""
    if np.any(np.asarray(half) > limit + 1e-6):  # float32 sizes may round up
        raise ValueError(f"obstacle half sizes {np.round(half, 4).tolist()} exceed the compiled "
                         f"maximum {limit.tolist()} of geom '{C.OBSTACLE_GEOM}' in scene.xml")


def home_qpos(model: mujoco.MjModel, start_z: float = 0.0) -> np.ndarray:
    """The ``home`` keyframe's qpos, lifted onto a surface at ``start_z``."""
    qpos = model.key(C.HOME_KEY).qpos.copy()
    qpos[2] += start_z
    return qpos


def obstacle_geom_id(model) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, C.OBSTACLE_GEOM)


def mocap_ids(model) -> tuple[int, int]:
    """(obstacle, target) indices into ``mocap_pos``."""
    return (int(model.body(C.OBSTACLE_BODY).mocapid[0]), int(model.body(C.TARGET_BODY).mocapid[0]))


def with_box_size(mjx_model, geom_id: int, half):
    """An MJX model whose obstacle box has half sizes ``half``; under ``vmap`` only
    ``geom_size`` becomes batched, so a batch of envs holds a batch of obstacle sizes."""
    return mjx_model.replace(geom_size=mjx_model.geom_size.at[geom_id].set(half))


def place_mocap(mocap_pos, mocap_ids_: tuple[int, int], lay: Layout):
    """``mocap_pos`` with the obstacle and target moved to a layout (JAX arrays)."""
    obstacle, target = mocap_ids_
    return mocap_pos.at[obstacle].set(lay.box_pos).at[target].set(lay.target_pos)
