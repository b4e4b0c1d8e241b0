"""Planar kinematics of the Stephenson III six-bar hind leg.

Used to *design* the leg (``tools/design_hindleg.py``) and to document it; the simulation itself
closes the loops with MuJoCo ``connect`` equalities, and the tests measure the foot path there.

Sagittal plane, x forward, z up, origin at the femur pivot F on the torso. Links:

* torso (ground, ternary): pivots F, O4 (flexor), O6 (coxa link)
* femur (binary, driven): F -> knee A
* extensor (ternary coupler): A, B, C
* flexor (binary rocker): O4 -> B
* tibia (binary, carries the foot): C -> D, foot E on the tibia beyond D
* coxa (binary rocker): O6 -> D
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SixBar:
    """Geometry of one hind leg, metres and radians."""

    femur: float  # |FA|
    o4: tuple[float, float]  # flexor pivot on the torso
    flexor: float  # |O4 B|
    ab: float  # |AB| on the extensor
    c_uv: tuple[float, float]  # C in the extensor frame (u along AB, v normal)
    o6: tuple[float, float]  # coxa pivot on the torso
    coxa: float  # |O6 D|
    cd: float  # |CD| on the tibia
    e_uv: tuple[float, float]  # foot E in the tibia frame (u along CD, v normal)
    branch_b: float = 1.0  # which circle intersection gives B (+1 / -1)
    branch_d: float = 1.0  # which circle intersection gives D


def _circle_meet(p, r_p, q, r_q, branch):
    """Intersection of circles (p, r_p) and (q, r_q); NaN where they do not meet."""
    d_vec = q - p
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    a = (r_p**2 - r_q**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(r_p**2 - a**2, 0.0)) * np.where(r_p**2 - a**2 < 0, np.nan, 1.0)
    unit = d_vec / d
    normal = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
    return p + a * unit + branch * h * normal


def _frame_point(origin, toward, uv):
    unit = (toward - origin) / np.linalg.norm(toward - origin, axis=-1, keepdims=True)
    normal = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
    return origin + uv[0] * unit + uv[1] * normal


def solve(leg: SixBar, theta: np.ndarray) -> dict[str, np.ndarray]:
    """Joint positions for femur angles ``theta`` (angle of FA from +x, about -y so x->z)."""
    theta = np.atleast_1d(theta)
    f = np.zeros((theta.size, 2))
    a = leg.femur * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    o4 = np.broadcast_to(np.asarray(leg.o4), a.shape)
    o6 = np.broadcast_to(np.asarray(leg.o6), a.shape)
    b = _circle_meet(a, leg.ab, o4, leg.flexor, leg.branch_b)
    c = _frame_point(a, b, leg.c_uv)
    d = _circle_meet(c, leg.cd, o6, leg.coxa, leg.branch_d)
    e = _frame_point(c, d, leg.e_uv)
    return {"F": f, "A": a, "B": b, "C": c, "D": d, "E": e, "O4": o4, "O6": o6}


def straightness(path: np.ndarray) -> float:
    """Max distance of a path from its chord, divided by the chord length."""
    chord = path[-1] - path[0]
    length = np.linalg.norm(chord)
    rel = path - path[0]
    dist = np.abs(rel[:, 0] * chord[1] - rel[:, 1] * chord[0]) / length
    return float(dist.max() / length)
