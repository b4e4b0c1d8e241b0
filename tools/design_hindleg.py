"""Search Stephenson III six-bar geometries whose foot path is close to a straight line.

Run: ``python tools/design_hindleg.py`` (about 6 minutes on 2 cores). Prints the best geometry and
its straightness and saves it to ``xml/hindleg_design.json``; ``tools/build_robot_xml.py`` turns
that into ``xml/locust.xml``; ``docs/robot.md`` documents the result.

Requirements encoded as penalties: the foot chord points backward and down at about 60 degrees
(so the thrust line passes near the centre of mass), the stroke is at least 7 cm, every pivot on
the torso lies inside the torso, every link is 1-9 cm, the foot advances monotonically, and both
closing joints keep a transmission angle away from the dead-centre positions.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution

from locust_mjx.robot.linkage import SixBar, solve, straightness

DESIGN_JSON = Path(__file__).resolve().parents[1] / "xml" / "hindleg_design.json"
CHORD_ANGLE = np.deg2rad(-120.0)  # backward and down, 60 deg below horizontal
MIN_STROKE = 0.075
BOUNDS = [
    (0.025, 0.06),  # femur
    (-0.02, 0.06), (-0.01, 0.025),  # o4
    (0.01, 0.08),  # flexor
    (0.01, 0.08),  # ab
    (-0.04, 0.08), (-0.04, 0.04),  # c_uv
    (-0.02, 0.06), (-0.01, 0.025),  # o6
    (0.01, 0.08),  # coxa
    (0.01, 0.08),  # cd
    (-0.02, 0.09), (-0.03, 0.03),  # e_uv
    (-np.pi, np.pi),  # theta0
    (np.deg2rad(50), np.deg2rad(150)),  # sweep
]


def unpack(x, branch_b, branch_d):
    leg = SixBar(x[0], (x[1], x[2]), x[3], x[4], (x[5], x[6]), (x[7], x[8]), x[9], x[10],
                 (x[11], x[12]), branch_b, branch_d)
    return leg, x[13], x[14]


def _sin_between(p, q, r):
    """|sin| of the angle at q between q->p and q->r."""
    u, w = p - q, r - q
    cross = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    return np.abs(cross) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))


def cost(x, branch_b, branch_d, n=60):
    leg, theta0, sweep = unpack(x, branch_b, branch_d)
    pts = solve(leg, theta0 + np.linspace(0.0, sweep, n))
    e = pts["E"]
    if not np.all(np.isfinite(e)):
        return 10.0
    chord = e[-1] - e[0]
    length = np.linalg.norm(chord)
    if length < 1e-4:
        return 10.0
    penalty = 0.0
    ang = np.arctan2(chord[1], chord[0])
    penalty += max(0.0, abs(np.angle(np.exp(1j * (ang - CHORD_ANGLE)))) - np.deg2rad(8)) * 2
    penalty += max(0.0, MIN_STROKE - length) * 50
    # crouched foot sits below the femur pivot, 4-5 cm down and within 2 cm fore/aft
    penalty += max(0.0, abs(e[0, 0]) - 0.02) * 50 + max(0.0, abs(e[0, 1] + 0.045) - 0.005) * 50
    progress = (e - e[0]) @ (chord / length)
    penalty += np.maximum(0.0, -np.diff(progress)).sum() * 100
    trans = min(_sin_between(pts["A"], pts["B"], pts["O4"]).min(),
                _sin_between(pts["C"], pts["D"], pts["O6"]).min())
    penalty += max(0.0, 0.35 - trans) * 2
    # every moving joint stays below the top of the torso, above the ground (the foot's level
    # while it pushes) and inside the body's length
    for k in "ABCD":
        penalty += np.maximum(0.0, pts[k][:, 1] - 0.025).sum()
        penalty += np.maximum(0.0, e[:, 1] + 0.01 - pts[k][:, 1]).sum()
        penalty += np.maximum(0.0, np.abs(pts[k][:, 0] + 0.02) - 0.07).sum()
    return straightness(e) + penalty


def main():
    best = None
    for branch_b in (1.0, -1.0):
        for branch_d in (1.0, -1.0):
            res = differential_evolution(cost, BOUNDS, args=(branch_b, branch_d), seed=0,
                                         popsize=25, maxiter=400, tol=1e-9, polish=True)
            print(f"branches {branch_b:+.0f} {branch_d:+.0f}: cost {res.fun:.5f}")
            if best is None or res.fun < best[0]:
                best = (res.fun, res.x, branch_b, branch_d)
    fun, x, bb, bd = best
    leg, theta0, sweep = unpack(x, bb, bd)
    e = solve(leg, theta0 + np.linspace(0, sweep, 200))["E"]
    print("cost", fun, "straightness", straightness(e), "stroke", np.linalg.norm(e[-1] - e[0]))
    print(repr(leg))
    print("theta0", theta0, "sweep", sweep)
    out = {"leg": {k: (list(map(float, v)) if isinstance(v, tuple) else float(v))
                   for k, v in asdict(leg).items()},
           "theta0": float(theta0), "sweep": float(sweep),
           "straightness": straightness(e), "stroke": float(np.linalg.norm(e[-1] - e[0]))}
    DESIGN_JSON.write_text(json.dumps(out, indent=2) + "\n")
    print("wrote", DESIGN_JSON)


if __name__ == "__main__":
    main()
