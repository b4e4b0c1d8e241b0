"""MJX against plain MuJoCo on the raw physics: one open-loop scripted jump, no env code.

The scripted jump (``locust_mjx.robot.scripted``: settle under the hold PD, femur push, tuck) is run
once in CPU MuJoCo and its per-physics-step controls are recorded, rounded to float32 once.
Those exact controls are then replayed open loop from the ``home`` keyframe through
``mujoco.mj_step`` (float64) and through ``mjx.step`` (float32, one jitted ``lax.scan``), and
the two are compared at every physics step on the robot's body positions (``xpos``), hinge
angles (``qpos``) and torso attitude, phase by phase, and on the jump's landmarks. Nothing of
the env (observations, rewards, features, episodes) takes part.

What divergence to expect, from the solver settings (``model.opt``, checked below): Newton, at
most 2 iterations of at most 4 line-search steps, tolerance 1e-8, 1 ms Euler steps with
eulerdamp off, pyramidal cones. Measured on this model (mujoco 4.0.1, mujoco-mjx 3.17.0, jax
0.10.2, XLA:CPU):

* float32 against float64 alone is invisible: the robot is not chaotic before touch-down (a
  1e-6 m/s nudge of the CPU run's qvel moves no body by more than 0.3 um over the whole run),
  so rounding stays at the 1e-7 m it starts at; settling agrees to 1e-7 m and 5e-7 rad.
* early stopping is not a source either: CPU MuJoCo stops after 1 Newton iteration on 1566 of
  the 1701 steps (improvement < 1e-8) while MJX in float32 cannot resolve that and runs both,
  but forcing the CPU to run both (tolerance 0) leaves its run bitwise unchanged; nor is the
  truncation: converging both solvers (50 iterations, 50 line-search steps) leaves the MJX-CPU
  gap as it is (12.6 mm against 12.7 mm in the flight).
* the gap comes from one modelling difference: MuJoCo 4's reference acceleration of the
  ``connect`` rows (the six-bar's loop closures) includes -Jdot*v, the anchors' velocity-
  product acceleration; MJX 3.17's JAX back end has aref = -B*J*v - K*I*r without it
  (:func:`test_known_gap_is_the_loop_closure_jdot_term` pins this). The term is 0.002 m/s^2
  while the linkage is slow (settling) but 73 m/s^2 at take-off and 161 m/s^2 as the tuck
  starts, so the two leave the ground with different pitch rates: 0.15 rad of torso pitch and
  13 mm of body position apart at touch-down, the hinge angles within 0.008 rad. (Adding the
  term to MJX, an experiment not kept here, cuts the flight gap to 0.12 mm and 0.0007 rad of
  pitch, the landing's to 0.6 mm and 0.002 rad, in float32 as in float64.)
* after touch-down the two land 2 ms apart with different attitudes and the contacts resolve
  differently: within 50 ms the gap grows to 13 mm and 0.19 rad of hinge angle; after that the
  links (which collide with the floor) reach the ground in different places, and
  the settling robot's pose drifts apart to 93 mm and 0.73 rad. The rest phase's tolerance only
  catches gross errors (a body through the floor, an exploded state).

So: tight before the push (float rounding, a 20-50x margin), and from the push on about twice
what the Jdot*v gap gives (the gap is deterministic: the margin guards against anything new,
e.g. a wrong option, a dropped constraint or contact, a control that is not the CPU's: one
control step changed on the MJX side only fails the settle, push or flight phase). Once MJX
has the term, the push, flight and landing tolerances can be cut some 40-fold.
"""

import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from locust_mjx import constants as C
from locust_mjx.env import scene
from locust_mjx.env.config import EnvConfig
from locust_mjx.robot import scripted

# Largest differences allowed per phase (phases on the CPU replay's own timeline): body
# positions (m, over every robot body), hinge angles (rad), torso attitude (rad). Measured
# (MJX float32 - CPU float64, 2 cores, jax 0.10.2): see the comment on each row.
TOLERANCES = {
    "settle": (2e-6, 2e-5, 2e-5),  # measured 1.0e-7 m, 5.4e-7 rad, 3.9e-7 rad
    "push": (4e-4, 8e-3, 6e-3),  # measured 0.17 mm, 0.0036 rad, 0.0023 rad
    "flight": (25e-3, 0.016, 0.30),  # measured 12.7 mm, 0.0080 rad, 0.151 rad
    "landing": (30e-3, 0.40, 0.30),  # first 50 ms on the ground: 13.3 mm, 0.185, 0.150 rad
    "rest": (0.20, 1.5, 1.1),  # after them: 92.7 mm, 0.727 rad, 0.545 rad (links on the floor)
}
LANDING_STEPS = 50  # physics steps of the landing phase (50 ms); the rest follows
APEX_TOL = 5e-3  # m; measured +2.0 mm (MJX higher)
LANDING_X_TOL = 3e-3  # m; measured +0.7 mm (MJX further)
EVENT_TOL_STEPS = 5  # take-off and touch-down steps; measured 0 and +2 (MJX later)
CAP_TOL = 1e-4  # m, MJX with the contact cap against MJX without: measured 5.0 um
MIN_FLIGHT_STEPS = round(scripted.MIN_FLIGHT_S / 1e-3)  # clear this long is flight (1 ms steps)


@pytest.fixture(scope="module")
def model():
    return scene.load_model()


@pytest.fixture(scope="module")
def recording(model):
    """The scripted jump in CPU MuJoCo (closed loop): its controls per physics step, settling
    included, rounded to float32 so that both replays get exactly the same numbers."""
    ctrl = []
    jump = scripted.run_scripted_jump(model, mujoco.MjData(model),
                                      on_step=lambda d: ctrl.append(d.ctrl.copy()))
    return np.asarray(ctrl, np.float32), jump


def robot_bodies(model) -> np.ndarray:
    return np.flatnonzero(model.body_rootid == model.body(C.TORSO).id)


def hinge_qpos(model) -> np.ndarray:
    return model.jnt_qposadr[model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE]


def floor_geoms(model) -> np.ndarray:
    """The robot geoms that can touch the floor."""
    floor = model.geom(C.FLOOR_GEOM).id
    robot = np.isin(model.geom_bodyid, robot_bodies(model))
    hits = ((model.geom_contype & model.geom_conaffinity[floor])
            | (model.geom_conaffinity & model.geom_contype[floor])) != 0
    return np.flatnonzero(robot & hits)


def clearance(model, geoms, xpos, xmat) -> np.ndarray:
    """(T,) height of the lowest point of ``geoms`` above the floor (z = 0) per step, from the
    geoms' world positions (T, G, 3) and orientations (T, G, 3, 3): the same for both
    simulators, so each one's take-off and touch-down come from its own trajectory."""
    size = model.geom_size[geoms]
    down = np.abs(xmat[..., 2, :])  # |R[2, j]|: how far each local axis reaches down
    low = np.empty(xpos.shape[:2])
    for k, (g, s) in enumerate(zip(geoms, size, strict=True)):
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            low[:, k] = s[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            low[:, k] = s[0] + down[:, k, 2] * s[1]
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            low[:, k] = down[:, k] @ s
        else:
            raise NotImplementedError(f"floor-touching geom {model.geom(g).name} of type {kind}")
    return (xpos[..., 2] - low).min(axis=1)


def jump_events(clear: np.ndarray, push: int) -> tuple[int, int]:
    """(take-off, touch-down) step indices: the first step after the push that starts
    ``MIN_FLIGHT_STEPS`` clear of the floor, and the next step in contact after it."""
    air = clear > 0
    takeoff = next(i for i in range(push, len(air) - MIN_FLIGHT_STEPS)
                   if air[i:i + MIN_FLIGHT_STEPS + 1].all())
    return takeoff, takeoff + int(np.argmin(air[takeoff:]))


def standard_aref(data, rows: int) -> np.ndarray:
    """aref = -B*v - K*I*r on the first ``rows`` constraint rows of a CPU data (no Jdot*v)."""
    k, b, imp, _ = data.efc_KBIP[:rows].T
    return -b * data.efc_vel[:rows] - k * imp * data.efc_pos[:rows]


def loop_rows(model) -> int:
    assert np.all(model.eq_type == mujoco.mjtEq.mjEQ_CONNECT)  # the six-bar's loop closures
    return 3 * model.neq


def reset(model) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(C.HOME_KEY).id)
    return data


@pytest.fixture(scope="module")
def cpu(model, recording):
    """Open-loop replay in plain MuJoCo (float64)."""
    ctrl, _ = recording
    geoms, rows = floor_geoms(model), loop_rows(model)
    data = reset(model)
    out = {k: [] for k in ("xpos", "qpos", "qvel", "geom_xpos", "geom_xmat", "jdot_gap", "ncon")}
    for u in ctrl.astype(np.float64):
        data.ctrl[:] = u
        mujoco.mj_step(model, data)
        assert np.all(data.efc_type[:rows] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        # after mj_step (as after mjx.step) qpos and qvel are the new state, while xpos,
        # geom_xpos and the constraint rows are still those of the state before the step
        out["xpos"].append(data.xpos.copy())
        out["qpos"].append(data.qpos.copy())
        out["qvel"].append(data.qvel.copy())
        out["geom_xpos"].append(data.geom_xpos[geoms].copy())
        out["geom_xmat"].append(data.geom_xmat[geoms].reshape(-1, 3, 3).copy())
        out["jdot_gap"].append(data.efc_aref[:rows] - standard_aref(data, rows))
        out["ncon"].append(data.ncon)  # the contacts that touch (CPU MuJoCo's broadphase)
    return {k: np.asarray(v) for k, v in out.items()}


def mjx_replay(model, ctrl: np.ndarray) -> dict:
    """The replay through ``mjx.step`` in one jitted scan (float32), from ``home``."""
    geoms, rows = floor_geoms(model), loop_rows(model)
    mx = mjx.put_model(model)
    key = model.key(C.HOME_KEY).id
    d0 = mjx.make_data(mx)
    d0 = d0.replace(qpos=jnp.asarray(model.key_qpos[key], jnp.float32),
                    qvel=jnp.asarray(model.key_qvel[key], jnp.float32),
                    mocap_pos=jnp.asarray(model.key_mpos[key].reshape(-1, 3), jnp.float32),
                    mocap_quat=jnp.asarray(model.key_mquat[key].reshape(-1, 4), jnp.float32))

    def rollout(data, controls):
        def body(d, u):
            d = mjx.step(mx, d.replace(ctrl=u))
            # MJX 3.x keeps the constraint arrays on the impl; these rows are the pre-step state's
            return d, (d.xpos, d.qpos, d.qvel, d.geom_xpos[geoms], d.geom_xmat[geoms],
                       d._impl.efc_aref[:rows])

        return jax.lax.scan(body, data, controls)[1]

    start = time.perf_counter()
    out = jax.block_until_ready(jax.jit(rollout)(d0, jnp.asarray(ctrl)))
    print(f"\nMJX: {len(ctrl)} steps compiled and run in {time.perf_counter() - start:.1f} s")
    names = ("xpos", "qpos", "qvel", "geom_xpos", "geom_xmat", "aref")
    return {k: np.asarray(v, np.float64) for k, v in zip(names, out, strict=True)}


@pytest.fixture(scope="module")
def mjx_run(model, recording):
    """The same replay through ``mjx.step``, every candidate contact solved."""
    return mjx_replay(model, recording[0])


@pytest.fixture(scope="module")
def phases(model, recording, cpu):
    """Step ranges of the CPU replay: settle, push (to take-off), flight, landing (50 ms from
    touch-down) and rest (to the end)."""
    _, jump = recording
    push = jump["settle_steps"]
    takeoff, touchdown = jump_events(clearance(model, floor_geoms(model), cpu["geom_xpos"],
                                               cpu["geom_xmat"]), push)
    return {"settle": (0, push), "push": (push, takeoff), "flight": (takeoff, touchdown),
            "landing": (touchdown, touchdown + LANDING_STEPS), "rest": (touchdown + LANDING_STEPS,
                                                                        len(cpu["qpos"]))}


def attitude_error(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between unit quaternions (..., 4) (w, x, y, z), well conditioned
    near zero (unlike arccos of the dot product)."""
    wa, va = qa[..., :1], qa[..., 1:]
    wb, vb = qb[..., :1], qb[..., 1:]
    # vector part of conj(qa) * qb
    rel = wa * vb - wb * va - np.cross(va, vb)
    w = np.abs((wa * wb).sum(-1) + (va * vb).sum(-1))
    return 2 * np.arctan2(np.linalg.norm(rel, axis=-1), w)


def test_solver_settings_are_the_ones_argued(model):
    """The tolerances rest on these settings (module docstring): re-measure if they move."""
    opt = model.opt
    assert opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert (opt.iterations, opt.ls_iterations, opt.tolerance) == (2, 4, 1e-8)
    assert opt.timestep == 0.001 and opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP


def test_cpu_replay_is_the_scripted_jump(model, recording, cpu, phases):
    """The open-loop replay of the float32-rounded controls reproduces the closed-loop run, and
    the geometric floor clearance finds MuJoCo's own take-off and touch-down."""
    _, jump = recording
    push, dt = jump["settle_steps"], model.opt.timestep
    takeoff, touchdown = phases["flight"]
    assert takeoff == push + round(jump["takeoff_time"] / dt) - 1
    assert touchdown == push + round((jump["takeoff_time"] + jump["flight_time"]) / dt) - 1
    torso_x, torso_z = cpu["qpos"][:, 0], cpu["qpos"][:, 2]
    assert torso_x[touchdown] - torso_x[push - 1] == pytest.approx(jump["distance"], abs=1e-6)
    assert torso_z.max() == pytest.approx(jump["apex"], abs=1e-6)


def test_mjx_follows_cpu_step_by_step(model, cpu, mjx_run, phases):
    """Every physics step of the whole jump, phase by phase, within :data:`TOLERANCES`."""
    bodies, hinges = robot_bodies(model), hinge_qpos(model)
    errors = {  # per step: the largest over bodies, over hinges
        "body position": np.linalg.norm(mjx_run["xpos"][:, bodies] - cpu["xpos"][:, bodies],
                                        axis=-1).max(1),
        "hinge angle": np.abs(mjx_run["qpos"][:, hinges] - cpu["qpos"][:, hinges]).max(1),
        "torso attitude": attitude_error(mjx_run["qpos"][:, 3:7], cpu["qpos"][:, 3:7]),
    }
    failures = []
    print()
    for name, (a, b) in phases.items():
        measured = [err[a:b].max() for err in errors.values()]
        print(f"{name:8s} steps {a:4d}-{b:4d}: body pos {measured[0] * 1e3:8.4f} mm, hinge "
              f"{measured[1]:.2e} rad, attitude {measured[2]:.2e} rad")
        for (what, err), m, tol in zip(errors.items(), measured, TOLERANCES[name], strict=True):
            if not m <= tol:
                failures.append(f"{name}: {what} off by {m:.3g} > {tol:.3g} "
                                f"(worst at step {a + int(np.argmax(err[a:b]))})")
    assert not failures, "; ".join(failures)


def test_the_contact_cap_keeps_every_touching_contact(model, recording, cpu, mjx_run):
    """EnvConfig.max_contacts: MJX keeping the deepest 24 of the 112 candidate contacts
    replays the scripted jump as MJX solving all of them, while no more touch than it keeps
    (CPU MuJoCo's broadphase counts them). (That a cap below what touches changes the motion:
    tests/test_bench.py, the contacts section's cap of 4.)"""
    ctrl, _ = recording
    cap, touching = EnvConfig().max_contacts, int(cpu["ncon"].max())
    capped_model = scene.load_model(max_contacts=cap)
    assert mjx.make_data(mjx.put_model(model))._impl.ncon == 112
    assert mjx.make_data(mjx.put_model(capped_model))._impl.ncon == cap and 4 < touching < cap
    capped = mjx_replay(capped_model, ctrl)
    robot = robot_bodies(model)
    gap = np.abs(capped["xpos"][:, robot] - mjx_run["xpos"][:, robot]).max()
    assert gap < CAP_TOL, gap


def test_jump_landmarks_agree(model, recording, cpu, mjx_run):
    """Apex height, landing x and the take-off and touch-down steps, each found on each
    simulator's own trajectory."""
    _, jump = recording
    push, geoms = jump["settle_steps"], floor_geoms(model)
    marks = {}
    for name, run in (("cpu", cpu), ("mjx", mjx_run)):
        takeoff, touchdown = jump_events(clearance(model, geoms, run["geom_xpos"], run["geom_xmat"]),
                                         push)
        x = run["qpos"][:, :3]  # the torso's position, as scripted.run_scripted_jump measures
        marks[name] = {"apex": x[push:, 2].max(), "landing_x": x[touchdown, 0] - x[push - 1, 0],
                       "takeoff": takeoff, "touchdown": touchdown}
    print(f"\nlandmarks: {marks}")
    c, m = marks["cpu"], marks["mjx"]
    assert abs(m["apex"] - c["apex"]) <= APEX_TOL, (m["apex"], c["apex"])
    assert abs(m["landing_x"] - c["landing_x"]) <= LANDING_X_TOL, (m["landing_x"], c["landing_x"])
    assert abs(m["takeoff"] - c["takeoff"]) <= EVENT_TOL_STEPS, (m["takeoff"], c["takeoff"])
    assert abs(m["touchdown"] - c["touchdown"]) <= EVENT_TOL_STEPS, (m["touchdown"], c["touchdown"])


def test_known_gap_is_the_loop_closure_jdot_term(model, cpu, mjx_run, phases):
    """Pins the cause of the push-off gap that the tolerances allow for: CPU MuJoCo's loop-closure
    rows carry aref - (-B*v - K*I*r) = -Jdot*v, MJX's carry none. If this fails because MJX now
    has the term, cut the push, flight and landing tolerances (module docstring)."""
    rows = loop_rows(model)
    a, b = phases["push"][0], phases["flight"][1]  # push-off, tuck and flight
    gap = np.abs(cpu["jdot_gap"][a:b]).max(1)
    assert np.abs(cpu["jdot_gap"][:a]).max() < 0.1  # m/s^2: slow settling; measured 0.0018
    assert gap.max() > 50.0  # measured 73 m/s^2 at take-off, 161 as the tuck starts

    # CPU side: the extra term is -Jdot*v of the two anchors of each connect, at the pre-step state
    k = a + int(np.argmax(gap))
    data = reset(model)
    data.qpos[:], data.qvel[:] = cpu["qpos"][k - 1], cpu["qvel"][k - 1]
    mujoco.mj_forward(model, data)
    jdot_v = []
    for e in range(model.neq):
        acc = []
        for body, anchor in ((model.eq_obj1id[e], model.eq_data[e, :3]),
                             (model.eq_obj2id[e], model.eq_data[e, 3:6])):
            point = data.xpos[body] + data.xmat[body].reshape(3, 3) @ anchor
            jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacDot(model, data, jacp, jacr, point, body)
            acc.append(jacp @ data.qvel)
        jdot_v.append(acc[0] - acc[1])
    np.testing.assert_allclose(cpu["jdot_gap"][k], -np.concatenate(jdot_v), rtol=1e-6, atol=1e-6)

    # MJX side: at MJX's own pre-step states, from the push to touch-down, its aref is the
    # standard one (evaluated by CPU MuJoCo at those states)
    off_std, off_cpu = [], []
    for i in range(a, b):
        data.qpos[:], data.qvel[:] = mjx_run["qpos"][i - 1], mjx_run["qvel"][i - 1]
        mujoco.mj_forward(model, data)
        off_std.append(np.abs(mjx_run["aref"][i] - standard_aref(data, rows)).max())
        off_cpu.append(np.abs(mjx_run["aref"][i] - data.efc_aref[:rows]).max())
    print(f"\nloop rows, push to touch-down: CPU's Jdot*v up to {gap.max():.1f} m/s^2; MJX's aref "
          f"off the standard one by {max(off_std):.2g}, off CPU's by up to {max(off_cpu):.1f}")
    # measured 0.03 m/s^2 off the standard aref (float32), 162 m/s^2 off CPU MuJoCo's
    assert max(off_std) < 1.0, "MJX's loop rows are no longer aref = -B*v - K*I*r"
    assert max(off_cpu) > 0.5 * gap.max(), ("MJX now has CPU MuJoCo's Jdot*v term on the loop "
                                            "rows: tighten the push/flight/landing tolerances")
