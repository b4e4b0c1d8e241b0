"""Facts about the robot read off the compiled model: dimensions, mass, loop-closure residuals."""

from __future__ import annotations

from dataclasses import dataclass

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
    return loop_gaps(model, data.xpos, data.xmat)


def loop_gaps(model: mujoco.MjModel, xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """:func:`loop_residuals` from body positions (..., nbody, 3) and rotations (..., nbody, 9 or
    3, 3), e.g. a whole MJX trajectory: (..., loops)."""
    xpos, xmat = np.asarray(xpos), np.asarray(xmat)
    xmat = xmat.reshape(*xmat.shape[:-2], model.nbody, 3, 3) if xmat.shape[-1] == 9 else xmat
    out = []
    for name in C.LOOP_EQUALITIES:
        eq = model.equality(name).id
        b1, b2 = model.eq_obj1id[eq], model.eq_obj2id[eq]
        p1 = xpos[..., b1, :] + xmat[..., b1, :, :] @ model.eq_data[eq, 0:3]
        p2 = xpos[..., b2, :] + xmat[..., b2, :, :] @ model.eq_data[eq, 3:6]
        out.append(np.linalg.norm(p1 - p2, axis=-1))
    return np.stack(out, axis=-1)


@dataclass(frozen=True)
class Sweep:
    """A slow sweep of the femur through its range (gravity off, body floating)."""

    femur: np.ndarray  # (T,) femur angle, rad
    foot: np.ndarray  # (T, 3) left hind foot in the torso frame, m
    loop_residual: np.ndarray  # (T,) largest loop-closure residual, m
    femur_range: tuple[float, float]


def sweep_femur(n_steps: int = 1500, path=C.ROBOT_XML) -> Sweep:
    """Drive the femur by PD from its lower to its upper limit over ``n_steps`` physics steps."""
    m = mujoco.MjModel.from_xml_path(str(path))
    m.opt.gravity[:] = 0
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(C.HOME_KEY).id)
    joint = m.joint(C.FEMUR).id
    lo, hi = m.jnt_range[joint]
    qadr, dadr = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
    torso = m.body(C.TORSO).id
    femur, foot, residual = [], [], []
    for i in range(n_steps):
        goal = lo + (hi - lo) * min(1.0, i / (0.9 * n_steps))
        d.ctrl[C.HIND_ACTUATOR_ID] = np.clip(20 * (goal - d.qpos[qadr]) - 0.02 * d.qvel[dadr], -1, 1)
        mujoco.mj_step(m, d)
        rot = d.xmat[torso].reshape(3, 3)
        femur.append(d.qpos[qadr])
        foot.append(rot.T @ (d.site(C.HIND_FOOT_SITES[0]).xpos - d.xpos[torso]))
        residual.append(loop_residuals(m, d).max())
    return Sweep(np.array(femur), np.array(foot), np.array(residual), (float(lo), float(hi)))
