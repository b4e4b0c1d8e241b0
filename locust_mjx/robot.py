"""Facts about the robot read off the compiled model: dimensions, mass, loop-closure residuals."""

from __future__ import annotations

import mujoco
import numpy as np

from locust_mjx import constants as C


def load_robot() -> mujoco.MjModel:
    """The robot alone (no floor or obstacles)."""
    return mujoco.MjModel.from_xml_path(str(C.ROBOT_XML))


def robot_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Geoms that belong to the robot (every body below the torso)."""
    torso = model.body(C.TORSO).id
    root = model.body_rootid[model.geom_bodyid]
    return np.flatnonzero(root == torso)


def geom_extents(model: mujoco.MjModel, data: mujoco.MjData, ids) -> tuple[np.ndarray, np.ndarray]:
    """World-frame axis-aligned bounds (lo, hi) of boxes, spheres and capsules."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in ids:
        size, pos, mat = model.geom_size[g], data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            half = np.abs(mat) @ size
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            half = np.full(3, size[0])
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            half = np.abs(mat[:, 2]) * size[1] + size[0]
        else:
            raise ValueError(f"geom {model.geom(g).name!r}: type {kind} has no extent rule")
        lo, hi = np.minimum(lo, pos - half), np.maximum(hi, pos + half)
    return lo, hi


def overall_size(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """(length x, width y, height z) of the robot's bounding box at ``qpos``."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    lo, hi = geom_extents(model, data, robot_geom_ids(model))
    return hi - lo


def total_mass(model: mujoco.MjModel) -> float:
    torso = model.body(C.TORSO).id
    return float(model.body_subtreemass[torso])


def loop_residuals(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Distance (m) between the two anchor points of every ``connect`` loop closure.

    Computed from body poses, independently of MuJoCo's constraint rows: anchor on body1 is
    ``eq_data[0:3]`` and its partner on body2 is ``eq_data[3:6]``, both in body frames.
    """
    out = []
    for name in C.LOOP_EQUALITIES:
        eq = model.equality(name).id
        b1, b2 = model.eq_obj1id[eq], model.eq_obj2id[eq]
        p1 = data.xpos[b1] + data.xmat[b1].reshape(3, 3) @ model.eq_data[eq, 0:3]
        p2 = data.xpos[b2] + data.xmat[b2].reshape(3, 3) @ model.eq_data[eq, 3:6]
        out.append(np.linalg.norm(p1 - p2))
    return np.asarray(out)
