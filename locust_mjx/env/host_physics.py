"""CPU MuJoCo for a batch of envs, stepped in threads: the physics of ``EnvConfig.impl='mujoco'``.

Every env has its own ``MjModel`` (its obstacle's size and its episode's physics draw) and its
physics state in one row of NumPy arrays. A control step is one ``mujoco.rollout`` call per env
(its substeps under one control, in C), spread over a pool of threads; MuJoCo releases the GIL
while it steps, so the threads run at once.

What the env reads during a step comes from sensors added to the scene (:class:`Readout`):
MuJoCo's contact sensors list, after every substep, the contacts of each geom pair that the
env's hits and touch flags ask about (depth and normal), and actuator-force sensors give the
motor torques of the energy term. :mod:`locust_mjx.env.features` reads those contact lists as the CPU
twin reads ``MjData.contact``.

Why a call per env rather than one call for the batch: ``mujoco.rollout`` takes the solver's
warm starts in but does not give them back, and the scene's Newton solver (2 iterations) depends
on its warm start. A call per env on the thread's own ``MjData`` leaves the warm start there to be
read back, so that each env steps bit for bit as the twin's ``mj_step`` loop does.
"""

from __future__ import annotations

import copy
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from locust_mjx import constants as C
from locust_mjx.env import features as F
from locust_mjx.env import physics, scene

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_MOCAP_POS.value
# contact slots per hit sensor: the most contacts MuJoCo's colliders make between the obstacle
# box and a geom of this type (box-box 8, capsule-box 2); more in a step is an error, not a guess
HIT_SLOTS = {int(mujoco.mjtGeom.mjGEOM_BOX): 8, int(mujoco.mjtGeom.mjGEOM_CAPSULE): 2}
CHUNKS_PER_THREAD = 4  # envs are handed to the threads in this many pieces each, to even out
_CONDATA = mujoco.mjtConDataField
FOUND, DIST, NORMAL = (1 << int(f) for f in (_CONDATA.mjCONDATA_FOUND, _CONDATA.mjCONDATA_DIST,
                                             _CONDATA.mjCONDATA_NORMAL))
REDUCE_NONE, REDUCE_MINDIST = 0, 1


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ContactSlots:
    """Where a set of contact sensors put their contacts in ``sensordata``: one slot per contact
    a sensor can report, each for one geom pair."""

    geom: np.ndarray  # (slots, 2) the slot's geom pair
    found: np.ndarray  # (slots,) sensordata index of the sensor's count of matching contacts
    slot: np.ndarray  # (slots,) the slot's rank within its sensor
    capacity: np.ndarray  # (slots,) how many slots its sensor has
    dist: np.ndarray  # (slots,) sensordata index of the contact's distance
    normal_z: np.ndarray | None  # (slots,) of the z component of its normal (hit slots only)
    every_contact: bool  # the slots hold every matching contact (else the deepest ones)

    def read(self, sensordata):
        """(dist, normal_z) of every slot, ``sensordata`` of any leading shape; an empty slot
        reads as no contact (an infinite distance)."""
        found = sensordata[..., self.found]
        if self.every_contact and np.any(found > self.capacity):
            raise RuntimeError("a contact sensor found more contacts than it has slots: raise "
                               "host_physics.HIT_SLOTS for this geom type")
        dist = np.where(self.slot < found, sensordata[..., self.dist], np.inf)
        nz = None if self.normal_z is None else sensordata[..., self.normal_z]
        return dist, nz


@dataclass(frozen=True)
class Readout:
    """The scene with the env's sensors, and where they write."""

    model: mujoco.MjModel
    hits: ContactSlots  # every colliding robot geom but the feet with the obstacle box
    touch: ContactSlots  # the pairs of features.touch_pairs, the deepest contact of each
    force: np.ndarray  # (nu,) sensordata index of each actuator's force

    @classmethod
    def build(cls, scene_xml=C.SCENE_XML) -> Readout:
        base = scene.load_model(scene_xml)
        frame = F.Frame.from_model(base)
        spec = mujoco.MjSpec.from_file(str(scene_xml))
        names = _name_geoms(spec)
        hit_pairs = [(int(g), frame.obstacle_geom) for g in (frame.torso_geom, *frame.leg_geoms)]
        hit_slots = [HIT_SLOTS.get(int(base.geom_type[g]), 8) for g, _ in hit_pairs]
        touch_pairs = [(a, b) for a, bs in F.touch_pairs(frame) for b in bs]
        for k, ((a, b), n) in enumerate(zip(hit_pairs, hit_slots, strict=True)):
            _contact_sensor(spec, f"_hit{k}", names[a], names[b], FOUND | DIST | NORMAL,
                            REDUCE_NONE, n)
        for k, (a, b) in enumerate(touch_pairs):
            _contact_sensor(spec, f"_touch{k}", names[a], names[b], FOUND | DIST, REDUCE_MINDIST, 1)
        for name in C.ACTUATORS:
            spec.add_sensor(name=f"_force_{name}", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                            objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=name)
        model = spec.compile()
        _check_same_scene(base, model)
        adr = iter(model.sensor_adr)
        hits = _slots(hit_pairs, hit_slots, adr, with_normal=True)
        touch = _slots(touch_pairs, [1] * len(touch_pairs), adr, with_normal=False)
        force = np.array([next(adr) for _ in C.ACTUATORS])
        return cls(model, hits, touch, force)


def _name_geoms(spec: mujoco.MjSpec) -> list[str]:
    """Every geom's name (a sensor names its geoms), naming the unnamed ones; the spec lists the
    geoms in the compiled model's order (checked by :func:`_check_same_scene`)."""
    for i, geom in enumerate(spec.geoms):
        if not geom.name:
            geom.name = f"_geom{i}"
    return [g.name for g in spec.geoms]


def _contact_sensor(spec, name, geom1, geom2, data, reduce, slots) -> None:
    spec.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom1,
                    reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=geom2, intprm=[data, reduce, slots])


def _check_same_scene(base: mujoco.MjModel, model: mujoco.MjModel) -> None:
    """Sensors only read: the model with them must step the scene as compiled, geom for geom."""
    same = (model.ngeom == base.ngeom and model.nbody == base.nbody and model.nq == base.nq
            and np.array_equal(model.geom_bodyid, base.geom_bodyid)
            and np.array_equal(model.geom_size, base.geom_size)
            and np.array_equal(model.body_mass, base.body_mass))
    if not same:
        raise RuntimeError("the scene compiled with the env's sensors differs from scene.xml")


def _slots(pairs, counts, adr, with_normal: bool) -> ContactSlots:
    """The slots of consecutive contact sensors (found, dist[, normal x y z] per slot): the
    hit sensors' (with normals) list every contact, the touch sensors' the deepest one."""
    width = 5 if with_normal else 2
    geom, found, slot, capacity, dist, nz = [], [], [], [], [], []
    for pair, n in zip(pairs, counts, strict=True):
        start = next(adr)
        for j in range(n):
            geom.append(pair)
            found.append(start)
            slot.append(j)
            capacity.append(n)
            dist.append(start + width * j + 1)
            nz.append(start + width * j + 4)
    return ContactSlots(np.array(geom), np.array(found), np.array(slot), np.array(capacity),
                        np.array(dist), np.array(nz) if with_normal else None,
                        every_contact=with_normal)


@dataclass
class Stepped:
    """What one control step of the batch gives."""

    state: np.ndarray  # (n, nstate) each env's state at the step's end (its start where diverged)
    warmstart: np.ndarray  # (n, nv)
    substeps: np.ndarray  # (n, substeps, nstate) the state after each physics substep
    sensordata: np.ndarray  # (n, substeps, nsensordata) the sensors of each substep
    end_sensordata: np.ndarray  # (n, nsensordata) the sensors of the state the step ends in
    diverged: np.ndarray  # (n,) bool: MuJoCo warned (a bad acceleration, a reset) or left NaNs


class ThreadedPhysics:
    """One ``MjModel`` per env and a pool of ``threads`` stepping them."""

    def __init__(self, readout: Readout, num_envs: int, substeps: int, threads: int | None = None):
        self.readout, self.n, self.substeps = readout, num_envs, substeps
        self.threads = usable_cores() if threads is None else threads
        if self.threads < 1:
            raise ValueError(f"threads = {self.threads} must be >= 1 (or None: every core)")
        self.models = [copy.deepcopy(readout.model) for _ in range(num_envs)]
        self.nominal = physics.Nominal.of(readout.model)
        self.box_limit = scene.max_box_half(readout.model)
        self._box_geom = scene.obstacle_geom_id(readout.model)
        m = readout.model
        self.nstate = mujoco.mj_stateSize(m, STATE_SPEC)
        self.qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME.value)
        self.qvel_at = self.qpos_at + m.nq
        self._chunks = [c for c in np.array_split(np.arange(num_envs),
                                                  self.threads * CHUNKS_PER_THREAD) if c.size]
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._local = threading.local()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()

    # --- the layout of a state row -------------------------------------------------------------
    def qpos(self, state):
        return state[..., self.qpos_at:self.qpos_at + self.readout.model.nq]

    def qvel(self, state):
        return state[..., self.qvel_at:self.qvel_at + self.readout.model.nv]

    def start_state(self, qpos, qvel) -> np.ndarray:
        """(n, nstate) rows at time 0 from (n, nq) positions and (n, nv) velocities."""
        state = np.zeros((len(qpos), self.nstate))
        state[:, self.qpos_at:self.qpos_at + qpos.shape[1]] = qpos
        state[:, self.qvel_at:self.qvel_at + qvel.shape[1]] = qvel
        return state

    # --- episodes ------------------------------------------------------------------------------
    def set_episode(self, i: int, box_half, draw: dict | None) -> None:
        """Env ``i``'s model for a new episode: its obstacle's half sizes, and its physics draw
        (from the nominal model, as the twin applies it)."""
        model = self.models[i]
        half = np.asarray(box_half, dtype=float)
        scene.check_box_fits(half, self.box_limit)
        model.geom_size[self._box_geom] = half
        if draw is not None:
            physics.apply_cpu(model, self.nominal, draw)

    # --- a control step ------------------------------------------------------------------------
    def step(self, state, warmstart, control) -> Stepped:
        """Every env ``substeps`` physics steps from its ``state`` row and solver ``warmstart``
        under its ``control`` rows ((n, substeps, nu + 3 nmocap): the motor commands and the
        mocap positions, ``CONTROL_SPEC``)."""
        m = self.readout.model
        out = Stepped(state=np.empty_like(state), warmstart=np.empty_like(warmstart),
                      substeps=np.empty((self.n, self.substeps, self.nstate)),
                      sensordata=np.empty((self.n, self.substeps, m.nsensordata)),
                      end_sensordata=np.empty((self.n, m.nsensordata)),
                      diverged=np.zeros(self.n, bool))
        state = np.ascontiguousarray(state, dtype=np.float64)
        warmstart = np.ascontiguousarray(warmstart, dtype=np.float64)
        control = np.ascontiguousarray(control, dtype=np.float64)

        def run(envs):
            data, pool = self._worker()
            for i in envs:  # as little Python as may be per env: the threads share the GIL
                one = slice(i, i + 1)
                pool.rollout([self.models[i]], [data], state[one], control[one],
                             control_spec=CONTROL_SPEC, skip_checks=True, nstep=self.substeps,
                             initial_warmstart=warmstart[one], state=out.substeps[one],
                             sensordata=out.sensordata[one])
                out.warmstart[i] = data.qacc_warmstart

        if self._pool is None:
            run(np.arange(self.n))
        else:
            for _ in self._pool.map(run, self._chunks):  # re-raises a worker's error here
                pass
        out.state[:], out.end_sensordata[:] = out.substeps[:, -1], out.sensordata[:, -1]
        out.diverged[:] = self._diverged(state, out.substeps)
        for i in np.flatnonzero(out.diverged):
            self._restore(i, state, control, out)
        return out

    def _diverged(self, state, substeps) -> np.ndarray:
        """(n,) where MuJoCo warned in a step: after a bad acceleration it resets the state (its
        clock to 0), and on any warning the rollout stops stepping (the clock stops), so the
        clock did not advance by the step's length; or where a state is not finite."""
        m = self.readout.model
        advanced = substeps[:, -1, 0] - state[:, 0]
        on_time = np.abs(advanced - self.substeps * m.opt.timestep) < 0.5 * m.opt.timestep
        return ~(on_time & np.all(np.isfinite(substeps[:, -1]), axis=-1))

    def _worker(self):
        """This thread's scratch ``MjData`` and single-threaded rollout."""
        local = self._local
        if not hasattr(local, "data"):
            local.data = mujoco.MjData(self.readout.model)
            local.rollout = rollout.Rollout(nthread=0)
        return local.data, local.rollout

    def _restore(self, i: int, state, control, out: Stepped) -> None:
        """A diverged env's step ends where it began, with the contacts of that state read as
        the twin reads them after putting its last good state back."""
        d, model = self._worker()[0], self.models[i]
        mujoco.mj_setState(model, d, state[i], STATE_SPEC)
        mujoco.mj_setState(model, d, control[i, 0], CONTROL_SPEC)
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(model, d)
        out.state[i], out.warmstart[i] = state[i], 0.0
        out.end_sensordata[i] = d.sensordata
