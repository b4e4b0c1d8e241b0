"""One episode's 3D scene for the HTML replay (:mod:`locust_mjx.evaluate.html_view`): the MuJoCo model's
geoms as viser scene nodes, the recorded motion as poses of the robot's bodies, and the
markers drawn on the ground (target, success circle, landing point, torso path).

Every geom is drawn from three unit meshes (box, sphere, cylinder) scaled to its size; a
capsule is a cylinder and two spheres. viser stores a buffer that repeats only once per
recording, so the geometry of the whole scene costs a few kilobytes per episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import mujoco
import numpy as np

from locust_mjx import constants as C
from locust_mjx.env import scene
from locust_mjx.evaluate.evaluation import Episode
from locust_mjx.evaluate.metrics import SUCCESS_ERROR

# The groups MuJoCo's viewer shows by default; group 3 holds the tibiae's collision copies,
# which lie inside the drawn ones.
VISIBLE_GROUPS = (0, 1, 2)
# A body whose pose moved less than this since it was last sent is not sent again, so a robot
# at rest (the hold, the end) adds nothing to the file
POS_TOL = 2e-4  # m
QUAT_TOL = 2e-3
LANDING_RGB = (30, 150, 70)
PATH_RGB = (90, 90, 90)
SUCCESS_RGB = (200, 40, 40)  # the target's colour


@dataclass(frozen=True)
class Motion:
    """Poses of every body of a replayed episode at the sampled times, each in its parent body's
    frame (the world's for the torso): the scene nests each body's frame in its parent's, so a
    hinge's body changes only its orientation, half the data of a world pose."""

    t: np.ndarray  # (F,) s
    pos: np.ndarray  # (F, nbody, 3)
    quat: np.ndarray  # (F, nbody, 4) w x y z
    torso: np.ndarray  # (F, 3) the torso's world position


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products, w x y z, over the last axis."""
    aw, av, bw, bv = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate([aw * bw - np.sum(av * bv, -1, keepdims=True),
                           aw * bv + bw * av + np.cross(av, bv)], axis=-1)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return _mul(_mul(q, np.concatenate([np.zeros_like(v[..., :1]), v], -1)), _conj(q))[..., 1:]


def body_motion(model: mujoco.MjModel, qpos: np.ndarray, t: np.ndarray, every: int,
                shift=(0.0, 0.0, 0.0)) -> Motion:
    """Forward kinematics of the recorded ``qpos`` rows, one in ``every`` and the last (the rest
    pose, where the landing is measured), the world moved by ``shift``."""
    rows = sorted(set(range(0, len(qpos), every)) | {len(qpos) - 1})
    data = mujoco.MjData(model)
    xpos, xquat = [], []
    for i in rows:
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        xpos.append(data.xpos.copy())
        xquat.append(data.xquat.copy())
    xpos, xquat = np.array(xpos) + np.asarray(shift, float), np.array(xquat)
    parent = model.body_parentid
    inv = _conj(xquat[:, parent])
    pos = _rotate(inv, xpos - xpos[:, parent])
    quat = _mul(inv, xquat)
    root = parent == 0
    pos[:, root], quat[:, root] = xpos[:, root], xquat[:, root]
    return Motion(np.asarray(t, float)[rows], pos.astype(np.float32), quat.astype(np.float32),
                  xpos[:, model.body(C.TORSO).id].astype(np.float32))


@cache
def unit_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a unit box (half sizes 1), sphere (radius 1) or cylinder (radius 1,
    half height 1, along z)."""
    import trimesh  # a dependency of viser

    mesh = {"box": lambda: trimesh.creation.box(extents=(2.0, 2.0, 2.0)),
            "sphere": lambda: trimesh.creation.icosphere(subdivisions=2, radius=1.0),
            "cylinder": lambda: trimesh.creation.cylinder(radius=1.0, height=2.0, sections=20)}[name]()
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def geom_parts(kind: int, size) -> list[tuple[str, tuple, tuple]]:
    """(unit mesh, scale, offset in the geom's frame) of the pieces that draw a geom; none for
    a plane (the floor, drawn once as a grid) and for the mesh, height-field and SDF types,
    which the model has none of."""
    G = mujoco.mjtGeom
    size = tuple(float(s) for s in size)
    r, centre = size[0], (0.0, 0.0, 0.0)
    if kind == G.mjGEOM_BOX:
        return [("box", size, centre)]
    if kind == G.mjGEOM_SPHERE:
        return [("sphere", (r, r, r), centre)]
    if kind == G.mjGEOM_ELLIPSOID:
        return [("sphere", size, centre)]
    if kind == G.mjGEOM_CYLINDER:
        return [("cylinder", (r, r, size[1]), centre)]
    if kind == G.mjGEOM_CAPSULE:
        return [("cylinder", (r, r, size[1]), centre), ("sphere", (r, r, r), (0.0, 0.0, size[1])),
                ("sphere", (r, r, r), (0.0, 0.0, -size[1]))]
    return []


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """The colour MuJoCo draws a geom in: its material's where it has one."""
    mat = model.geom_matid[g]
    return model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]


def drawn_geoms(model: mujoco.MjModel, body: int) -> list[int]:
    """A body's geoms that MuJoCo's viewer shows by default."""
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] == body
            and model.geom_group[g] in VISIBLE_GROUPS and geom_rgba(model, g)[3] > 0]


def _vec(x) -> tuple[float, ...]:
    return tuple(float(v) for v in x)


def add_geom(sc, name: str, model: mujoco.MjModel, g: int, size=None) -> None:
    """Geom ``g`` as a frame at its pose in its body's frame, holding its mesh pieces (a frame, so
    that a piece's scale does not scale its siblings)."""
    rgba = geom_rgba(model, g)
    sc.add_frame(name, show_axes=False, position=_vec(model.geom_pos[g]),
                 wxyz=_vec(model.geom_quat[g]))
    kind = model.geom_type[g]
    for i, (mesh, scale, offset) in enumerate(geom_parts(kind, model.geom_size[g] if size is None
                                                         else size)):
        vertices, faces = unit_mesh(mesh)
        sc.add_mesh_simple(f"{name}/{i}", vertices, faces, color=_vec(rgba[:3]), scale=scale,
                           position=offset, opacity=float(rgba[3]) if rgba[3] < 1 else None,
                           flat_shading=kind == mujoco.mjtGeom.mjGEOM_BOX)


def robot_bodies(model: mujoco.MjModel) -> list[int]:
    """The bodies that move with the robot: all but the world and the mocap bodies."""
    return [b for b in range(1, model.nbody) if model.body_mocapid[b] < 0]


def add_robot(sc, prefix: str, model: mujoco.MjModel, motion: Motion) -> dict:
    """A frame per robot body at its first pose, inside its parent's frame, holding the body's
    geoms; body -> its frame's handle, through which the motion moves it."""
    handles, names = {}, {0: prefix}
    for b in robot_bodies(model):  # parents come before their children
        names[b] = f"{names[model.body_parentid[b]]}/b{b}"
        handles[b] = sc.add_frame(names[b], show_axes=False, position=_vec(motion.pos[0, b]),
                                  wxyz=_vec(motion.quat[0, b]))
        for g in drawn_geoms(model, b):
            add_geom(sc, f"{names[b]}/g{g}", model, g)
    return handles


def add_task(sc, prefix: str, model: mujoco.MjModel, lay: scene.Layout, shift) -> None:
    """The obstacle or platform (none for flat tasks, whose box is parked under the floor) and
    the target, as the mocap bodies place them."""
    obstacle, target = scene.mocap_ids(model)
    box = scene.obstacle_geom_id(model)
    for b in range(model.nbody):
        mocap = model.body_mocapid[b]
        if mocap < 0 or (mocap == obstacle and float(lay.box_pos[2]) < 0):
            continue
        pos = lay.box_pos if mocap == obstacle else lay.target_pos
        sc.add_frame(f"{prefix}/m{b}", show_axes=False, position=_vec(np.asarray(pos) + shift))
        for g in drawn_geoms(model, b):
            add_geom(sc, f"{prefix}/m{b}/g{g}", model, g,
                     size=lay.box_half if g == box else None)


def surface_z(lay: scene.Layout, x: float, y: float) -> float:
    """Height of the ground at (x, y): the box's top inside its footprint, else the floor."""
    pos, half = np.asarray(lay.box_pos, float), np.asarray(lay.box_half, float)
    inside = abs(x - pos[0]) <= half[0] and abs(y - pos[1]) <= half[1] and pos[2] > 0
    return float(pos[2] + half[2]) if inside else 0.0


def circle(centre, radius: float, n: int = 48) -> np.ndarray:
    """Line segments (n, 2, 3) of a horizontal circle."""
    a = np.linspace(0, 2 * np.pi, n + 1)
    pts = np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a),
                    np.full_like(a, centre[2])], axis=-1)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def add_markers(sc, prefix: str, ep: Episode, motion: Motion, shift) -> None:
    """On the ground: the success circle round the target (3% of the distance), the landing
    point (the rest point the error is measured at) and the miss from it to the target; in the
    air: the torso's path."""
    m, lift = ep.metrics, 1e-3  # above the surface, so that it is not hidden in it
    target = np.asarray(ep.layout.target_pos, float) + shift + (0, 0, lift)
    landing = np.array([m.landing_x, m.landing_y, 0.0]) + shift
    landing[2] = surface_z(ep.layout, m.landing_x, m.landing_y) + lift
    sc.add_line_segments(f"{prefix}/success", circle(target, SUCCESS_ERROR * ep.task.distance),
                         colors=SUCCESS_RGB, thickness=1.5, thickness_units="screen")
    sc.add_line_segments(f"{prefix}/landing", circle(landing, 0.008, 24), colors=LANDING_RGB,
                         thickness=3.0, thickness_units="screen")
    sc.add_line_segments(f"{prefix}/miss", np.array([[landing, target]]), colors=LANDING_RGB,
                         thickness=1.5, thickness_units="screen")
    torso = motion.torso
    sc.add_line_segments(f"{prefix}/path", np.stack([torso[:-1], torso[1:]], axis=1),
                         colors=PATH_RGB, thickness=1.0, thickness_units="screen")


def pose_updates(motion: Motion, frame: int, sent: dict) -> list[tuple[int, object, object]]:
    """(body, position or None, wxyz or None) of the bodies whose pose at ``frame`` moved past the
    tolerances since they were last sent; ``sent`` (body -> (pos, wxyz)) is kept up to date."""
    out = []
    for b, (last_pos, last_quat) in sent.items():
        pos, quat = motion.pos[frame, b], motion.quat[frame, b]
        new_pos = pos if np.max(np.abs(pos - last_pos)) > POS_TOL else None
        new_quat = quat if np.max(np.abs(quat - last_quat)) > QUAT_TOL else None
        if new_pos is not None or new_quat is not None:
            sent[b] = (last_pos if new_pos is None else pos, last_quat if new_quat is None else quat)
            out.append((b, new_pos, new_quat))
    return out
