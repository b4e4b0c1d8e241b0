"""Write ``xml/locust.xml`` from the hind-leg design (``xml/hindleg_design.json``) and the body
dimensions below. Run after changing either: ``python tools/build_robot_xml.py``.

The reference configuration (all joint angles zero) is the crouched ``home`` stance: every body
frame sits on its joint with the torso's orientation, so the loops are assembled at qpos0 and the
``connect`` anchors on the second body are found by MuJoCo at compile time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from locust_mjx.robot.design import DESIGN, design_leg
from locust_mjx.robot.linkage import solve

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "xml" / "locust.xml"

# --- body and limbs (metres, kilograms) ---------------------------------------------------
TORSO_HALF = (0.062, 0.025, 0.016)
TORSO_MASS = 0.100  # 9 micro gear-motors, a 2S LiPo, controller and frame
F_POS = (-0.020, 0.0, -0.013)  # femur pivot in the torso frame (rear, at the belly)
HIND_Y = 0.035  # plane of each hind linkage
HIND_R = 0.0045  # radius of the hind links
HIND_MASS = {"femur": 0.006, "extensor": 0.004, "flexor": 0.002, "tibia": 0.004, "coxa": 0.002,
             "tarsus": 0.001}
# heel and toe (x along the ground) of the tarsus, and the radius of its contact sphere at the
# heel, which sits on the six-bar's foot point E. A sphere, not a capsule: MJX and CPU MuJoCo
# resolve sphere-box contacts alike, capsule-box contacts differently (a platform take-off
# diverged between the two within 30 ms with capsule feet).
TARSUS = (-0.004, 0.012, 0.004)
FORE_MOUNTS = {"fore0": (0.045, 0.030), "fore1": (0.045, -0.030), "fore2": (0.005, 0.030),
               "fore3": (0.005, -0.030)}  # (x, y) in the torso frame, at torso centre height - 5 mm
FORE_MOUNT_Z = -0.005
FORE_L1 = (0.030, np.deg2rad(-55.0))  # length, home angle from +x (front pair; mid pair mirrored)
FORE_L2_LEN = 0.040
FORE_R = 0.004
FORE_FOOT_R = 0.005
FORE_LINK_MASS = 0.003
# --- actuators (Nm at |action| = 1) --------------------------------------------------------
FORE_TORQUE = 0.3
FEMUR_TORQUE = 1.5
ARMATURE_MOTOR = 5e-5  # reflected rotor inertia of a geared micro motor (kg m^2)
ARMATURE_PASSIVE = 1e-6


def fmt(v):
    return " ".join(f"{x:.6g}" for x in v)


def xz(p, y=0.0):
    return (p[0], y, p[1])


COLORS = {"fore": "0.85 0.6 0.25 1", "femur": "0.8 0.2 0.2 1", "extensor": "0.2 0.4 0.8 1",
          "flexor": "0.3 0.75 0.8 1", "tibia": "0.55 0.3 0.7 1", "coxa": "0.85 0.75 0.2 1",
          "foot": "0.15 0.15 0.15 1"}


def capsule(name, frm, to, r, mass, part, cls="link"):
    n = f' name="{name}"' if name else ""
    return (f'<geom{n} class="{cls}" type="capsule" fromto="{fmt(frm)} {fmt(to)}" size="{r}" '
            f'mass="{mass:.6g}" rgba="{COLORS[part]}"/>')


def tibia_contact(end):
    """The tibia's collision capsule: the tibia to ``end`` (the foot point E, in its frame),
    stopped one radius short of it. The whole capsule, as thick as the foot sphere is wide,
    would reach half a millimetre below the foot and stand the robot on its shins; massless,
    so the visual capsule keeps the link's inertia, and hidden (group 3)."""
    u = np.asarray(end, float) / np.linalg.norm(end)
    return (f'<geom class="link" group="3" type="capsule" fromto="0 0 0 '
            f'{fmt(xz(np.asarray(end) - u * HIND_R))}" size="{HIND_R}" mass="0"/>')


def leg_points():
    return {k: v[0] for k, v in solve(design_leg(), np.array([DESIGN["theta0"]])).items()}


def hind_side(p, s, y):
    """Bodies of one side hanging from the femur, and its flexor / coxa rockers on the torso."""
    a, b, c, d, e = (np.asarray(p[k]) for k in "ABCDE")
    m = HIND_MASS
    ext = [capsule(None, xz((0, 0)), xz(b - a), HIND_R, m["extensor"] / 3, "extensor"),
           capsule(None, xz((0, 0)), xz(c - a), HIND_R, m["extensor"] / 3, "extensor"),
           capsule(None, xz(b - a), xz(c - a), HIND_R, m["extensor"] / 3, "extensor")]
    heel, toe, pad_r = TARSUS
    chain = f"""
      <body name="extensor_{s}" pos="{fmt(xz(a, y))}">
        <joint name="extensor_{s}" class="passive"/>
        {chr(10).join("        " + g for g in ext).strip()}
        <body name="tibia_{s}" pos="{fmt(xz(c - a))}">
          <joint name="tibia_{s}" class="passive"/>
          {capsule(None, xz((0, 0)), xz(e - c), HIND_R, m["tibia"], "tibia", cls="visual")}
          {tibia_contact(e - c)}
          <body name="tarsus_{s}" pos="{fmt(xz(e - c))}">
            <joint name="tarsus_{s}" class="tarsus"/>
            {capsule(None, (heel, 0, 0), (toe, 0, 0), pad_r * 0.75, m["tarsus"] * 0.8, "foot",
                     cls="visual")}
            <geom name="tarsus_{s}_foot" class="foot" type="sphere" size="{pad_r}" mass="{m["tarsus"] * 0.2:.6g}"/>
            <site name="hind_foot_{s}" pos="0 0 0" size="0.004"/>
          </body>
        </body>
      </body>"""
    o4, o6 = np.asarray(p["O4"]), np.asarray(p["O6"])
    f = np.array([F_POS[0], F_POS[2]])
    rockers = f"""
    <body name="flexor_{s}" pos="{fmt(xz(f + o4, y))}">
      <joint name="flexor_{s}" class="passive"/>
      {capsule(None, xz((0, 0)), xz(b - o4), HIND_R * 0.8, m["flexor"], "flexor")}
    </body>
    <body name="coxa_{s}" pos="{fmt(xz(f + o6, y))}">
      <joint name="coxa_{s}" class="passive"/>
      {capsule(None, xz((0, 0)), xz(d - o6), HIND_R * 0.8, m["coxa"], "coxa")}
    </body>"""
    loops = (f'<connect name="loop_b_{s}" body1="flexor_{s}" body2="extensor_{s}" '
             f'anchor="{fmt(xz(b - o4))}"/>\n    '
             f'<connect name="loop_d_{s}" body1="coxa_{s}" body2="tibia_{s}" '
             f'anchor="{fmt(xz(d - o6))}"/>')
    return chain, rockers, loops


def forelimb(name, x, y):
    length1, ang1 = FORE_L1
    if x < 0.02:  # middle pair leans back so the four feet spread along the body
        ang1 = np.pi - ang1
    v1 = np.array([np.cos(ang1), np.sin(ang1)]) * length1
    return v1


def build():
    p = leg_points()
    e = np.asarray(p["E"])
    ground_z = F_POS[2] + e[1] - TARSUS[2]  # lowest point of the hind pads, torso frame
    fore = []
    for i, (name, (x, y)) in enumerate(FORE_MOUNTS.items()):
        v1 = forelimb(name, x, y)
        drop = FORE_MOUNT_Z + v1[1] - FORE_FOOT_R - ground_z  # what link 2 must still descend
        dz = -drop
        dx = -np.sqrt(max(FORE_L2_LEN**2 - dz**2, 0.0)) * np.sign(v1[0])  # knee points out
        v2 = np.array([dx, dz])
        fore.append(f"""
    <body name="{name}_l1" pos="{fmt((x, y, FORE_MOUNT_Z))}">
      <joint name="{name}_l1" class="fore_l1"/>
      {capsule(None, (0, 0, 0), xz(v1), FORE_R, FORE_LINK_MASS, "fore")}
      <body name="{name}_l2" pos="{fmt(xz(v1))}">
        <joint name="{name}_l2" class="fore_l2"/>
        {capsule(None, (0, 0, 0), xz(v2), FORE_R, FORE_LINK_MASS * 0.8, "fore")}
        <geom name="{name}_foot" class="foot" type="sphere" pos="{fmt(xz(v2))}" size="{FORE_FOOT_R}" mass="{FORE_LINK_MASS * 0.2:.6g}"/>
        <site name="fore_foot_{i}" pos="{fmt(xz(v2))}" size="0.004"/>
      </body>
    </body>""")
    a = np.asarray(p["A"])
    femur_geoms = [capsule(None, (0, -HIND_Y, 0), (0, HIND_Y, 0), HIND_R, HIND_MASS["femur"] / 3,
                           "femur")]
    chains, rockers, loops = [], [], []
    for s, y in (("l", HIND_Y), ("r", -HIND_Y)):
        femur_geoms.append(capsule(None, (0, y, 0), xz(a, y), HIND_R, HIND_MASS["femur"] / 3,
                                   "femur"))
        c, r, lp = hind_side(p, s, y)
        chains.append(c)
        rockers.append(r)
        loops.append(lp)
    torso_z = -ground_z
    sweep = DESIGN["sweep"]
    nq_joints = 8 + 1 + 2 * 5
    home_q = fmt((0, 0, torso_z, 1, 0, 0, 0) + (0,) * nq_joints)
    return f"""<!-- Generated by tools/build_robot_xml.py from xml/hindleg_design.json: edit those,
     or edit here and keep docs/robot.md in step. Units: m, kg, s, N m. x forward, z up. -->
<mujoco model="locust">
  <compiler angle="radian" autolimits="true"/>
  <!-- Newton with 2 iterations and 4 line-search steps: 1.56x the MJX env rate of 4 and 8 for
       the same scripted jump (docs/performance.md); eulerdamp off because MJX does not
       implement it; 1 ms resolves the hind linkage, whose links sweep 60 deg in ~40 ms with
       1-4 g links (docs/robot.md shows the timestep study). -->
  <option timestep="0.001" solver="Newton" iterations="2" ls_iterations="4" jacobian="dense"
          integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0"/>
    <!-- stiff limits and loop closures: the light links have little inertia, so MuJoCo's
         default (solref 0.02) lets 1 N m push a limit by 0.6 rad; 0.002 s = 2 timesteps -->
    <joint type="hinge" axis="0 -1 0" solreflimit="0.002 1"/>
    <equality solref="0.002 1" solimp="0.95 0.99 0.001"/>
    <default class="visual"><geom group="1"/></default>
    <!-- every link collides with the floor, the obstacle and platforms (contype 2, which their
         conaffinity 3 takes), never with the robot itself; frictionless (condim 1): a link on
         an obstacle is a hit, so its contact only has to stop the link passing through, and 1
         solver row per contact instead of 4 keeps MJX's solver small. The feet are their
         contact spheres (class foot); the hind tarsus capsule is the foot's, visual only -->
    <default class="link"><geom group="1" contype="2" conaffinity="0" condim="1"/></default>
    <default class="foot">
      <geom contype="1" conaffinity="0" group="0" friction="0.9 0.01 0.001" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="passive"><joint damping="0.001" armature="{ARMATURE_PASSIVE}"/></default>
    <default class="tarsus">
      <joint range="-0.7 0.7" stiffness="0.05" damping="0.002" armature="{ARMATURE_PASSIVE}"/>
    </default>
    <default class="fore_l1">
      <joint range="-1.3 1.3" damping="0.002" armature="{ARMATURE_MOTOR}"/>
    </default>
    <default class="fore_l2">
      <joint range="-1.5 1.5" damping="0.002" armature="{ARMATURE_MOTOR}"/>
    </default>
    <default class="femur">
      <joint range="0 {sweep:.6g}" damping="0.002" armature="{ARMATURE_MOTOR}"/>
    </default>
  </default>
  <worldbody>
    <body name="torso" pos="0 0 {torso_z:.6g}">
      <freejoint name="root"/>
      <geom name="torso_box" class="foot" type="box" size="{fmt(TORSO_HALF)}" mass="{TORSO_MASS}"
            rgba="0.35 0.45 0.3 1"/>
      <site name="imu" pos="0 0 0" size="0.005"/>
      {"".join(fore).strip()}
      <body name="femur" pos="{fmt(F_POS)}">
        <joint name="femur" class="femur"/>
        {chr(10).join("        " + g for g in femur_geoms).strip()}
        {"".join(chains).strip()}
      </body>
      {"".join(rockers).strip()}
    </body>
  </worldbody>
  <equality>
    {chr(10).join("    " + lp for lp in loops).strip()}
  </equality>
  <actuator>
    <motor name="fore0_l1" joint="fore0_l1" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="fore0_l2" joint="fore0_l2" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="fore1_l1" joint="fore1_l1" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="fore1_l2" joint="fore1_l2" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="fore2_l1" joint="fore2_l1" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="fore2_l2" joint="fore2_l2" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="fore3_l1" joint="fore3_l1" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="fore3_l2" joint="fore3_l2" gear="{FORE_TORQUE}" ctrlrange="-1 1"/>
    <motor name="femur" joint="femur" gear="{FEMUR_TORQUE}" ctrlrange="-1 1"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="{home_q}"/>
  </keyframe>
</mujoco>
"""


def main():
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(build())
    print("wrote", OUT)


if __name__ == "__main__":
    main()
