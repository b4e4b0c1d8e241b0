"""The jumping environment in CPU MuJoCo for a batch of envs (``EnvConfig.impl='mujoco'``): what
training steps on a machine without an accelerator.

The physics is :class:`locust_mjx.env.host_physics.ThreadedPhysics`. Everything else is the code the
MJX env and the CPU twin run: an episode's start is :func:`episode.start` (JAX, jitted and
vmapped over the batch as the MJX env vmaps it), and the hold, latency, stage, reward,
termination and observation are :mod:`locust_mjx.env.episode` with ``xp=numpy`` on arrays with a
leading env axis (the twin calls the same functions on one env). So an env of the batch steps as
the twin does, bit for bit (tests/test_host_env.py).

:meth:`HostBatchEnv.advance` is one control step, as ``LocustEnv.batch_step``;
:meth:`HostBatchEnv.step` adds what :func:`locust_mjx.env.wrappers.wrap_for_training` adds to the MJX
env for training: the time limit as a truncation, the episode's return, and the reset of each
finished env to a fresh random task, its key drawn as the MJX env's wrappers draw it. A step whose
physics diverged ends the episode with its reward and metrics zeroed and the state of its start,
as in the MJX env.
"""

from __future__ import annotations

import jax
import numpy as np
from flax import struct

from locust_mjx import constants as C
from locust_mjx.env import episode, scene
from locust_mjx.env import features as F
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.host_physics import Readout, ThreadedPhysics
from locust_mjx.env.locust_env import substeps


@struct.dataclass
class HostState:
    """A batch of envs between two control steps, all NumPy: the env part of a training carry."""

    physics: np.ndarray  # (n, nstate) each env's MuJoCo state (host_physics.STATE_SPEC)
    warmstart: np.ndarray  # (n, nv) each env's solver warm start
    obs: np.ndarray  # (n, OBS_SIZE) float32
    reward: np.ndarray  # (n,)
    done: np.ndarray  # (n,) 1.0: the episode ended in this step (terminated, or the time limit)
    metrics: dict  # (n,) each: episode.transition's, and 'nonfinite'
    info: dict  # episode.initial_info's bookkeeping, per env
    # what the training wrappers keep (wrappers.wrap_for_training; only step() moves them)
    steps: np.ndarray  # (n,) control steps into the episode
    truncation: np.ndarray  # (n,) 1.0: the time limit ended the episode
    last_obs: np.ndarray  # (n, OBS_SIZE) the observation the step ended in, before a reset
    episode_return: np.ndarray  # (n,) the episode's summed reward (brax's 'sum_reward')


def _rows(tree):
    """Every array of ``tree`` C-contiguous. NumPy sums a row of 8 or more values pairwise where
    the row lies contiguous and one by one where it does not (as a gather along the last axis
    leaves it): contiguous rows give each env of the batch the sums the twin gets for one env."""
    return jax.tree.map(np.ascontiguousarray, tree)


def _put(envs, new, old):
    """``old`` (a tree of per-env arrays) with rows ``envs`` replaced by ``new``'s, leaf by leaf."""
    def put(a, b):
        b = np.array(b)
        b[envs] = a
        return b
    return jax.tree.map(put, new, old)


class HostBatchEnv:
    """``num_envs`` robots in CPU MuJoCo, stepped by ``threads`` threads (None: every core)."""

    def __init__(self, config: EnvConfig | None = None, num_envs: int = 1,
                 threads: int | None = None, scene_xml=C.SCENE_XML):
        self.cfg, self.num_envs = config or EnvConfig(), num_envs
        if num_envs < 1:
            raise ValueError(f"HostBatchEnv: num_envs = {num_envs} must be >= 1")
        self.readout = Readout.build(scene_xml)
        model = self.readout.model
        self.frame = F.Frame.from_model(model)
        self.n_substeps = substeps(self.cfg, model)
        self.physics = ThreadedPhysics(self.readout, num_envs, self.n_substeps, threads)
        scene.check_box_fits(scene.layout(scene.UP, 1.0, self.cfg.tasks.height[1], 0.0, 0.0).box_half,
                             scene.max_box_half(model))
        self._mocap = scene.mocap_ids(model)
        cfg, frame, home, nv = self.cfg, self.frame, scene.home_qpos(model), model.nv
        self._sampled = jax.jit(jax.vmap(lambda k: episode.sampled_start(k, cfg, frame, home, nv)))
        self._given = jax.jit(jax.vmap(lambda k, t: episode.start(k, t, cfg, frame, home, nv)))
        self._split = jax.jit(jax.vmap(jax.random.split))
        # the fresh starts of a step's finished envs are drawn for this many at a time (padded),
        # or for the whole batch where more finish, so that two programs serve every step
        self._few = max(1, num_envs // 8)
        self._hit_counts = np.unique(self.readout.hits.found)  # each hit sensor's contact count

    @property
    def observation_size(self) -> int:
        return F.OBS_SIZE

    @property
    def action_size(self) -> int:
        return self.readout.model.nu

    def close(self) -> None:
        self.physics.close()

    # --- episodes ----------------------------------------------------------------------------
    def reset(self, keys, tasks=None) -> HostState:
        """A batch of episodes, one per key: random tasks (as ``LocustEnv.reset`` splits its key),
        or the batched :class:`~locust_mjx.env.tasks.Task` ``tasks``."""
        keys = np.asarray(keys)
        if keys.shape[0] != self.num_envs:
            raise ValueError(f"HostBatchEnv.reset: {keys.shape[0]} keys for {self.num_envs} envs")
        out = self._sampled(keys) if tasks is None else self._given(keys, tasks)
        qpos, qvel, lay, info = jax.tree.map(np.asarray, jax.device_get(out))
        physics, obs = self._begin(qpos, qvel, lay, info, np.arange(self.num_envs))
        n, zero = self.num_envs, np.zeros(self.num_envs, np.float32)
        # the metrics a step gives, zero (as the MJX env's reset names them)
        snap = F.resting_snapshot(self.physics.qpos(physics), self.physics.qvel(physics),
                                  self.frame, np)
        _, _, metrics, _ = episode.transition(snap, info, np.zeros((n, self.action_size)), zero,
                                              self.frame, self.cfg, np)
        metrics = {**{k: zero for k in metrics}, "nonfinite": zero}
        return HostState(physics=physics, warmstart=np.zeros((n, self.readout.model.nv)), obs=obs,
                         reward=zero, done=zero, metrics=metrics, info=info, steps=zero,
                         truncation=zero, last_obs=obs, episode_return=zero)

    def _begin(self, qpos, qvel, lay, info, envs):
        """The models, state rows and first observations of new episodes of ``envs`` (the start
        values ``qpos``, ``qvel``, ``lay`` and ``info`` are of those envs only)."""
        for k, i in enumerate(envs):
            draw = None if "physics" not in info else {n: v[k] for n, v in info["physics"].items()}
            self.physics.set_episode(int(i), lay.box_half[k], draw)
        # as the twin: MuJoCo holds the start in float64, and the first observation reads it
        qpos, qvel = qpos.astype(np.float64), qvel.astype(np.float64)
        snap = F.resting_snapshot(qpos, qvel, self.frame, np)
        obs = episode.observe(snap, info, self.frame, np, self.cfg.target_frame)
        return self.physics.start_state(qpos, qvel), obs

    def _fresh_starts(self, keys):
        """:func:`episode.sampled_start` of each key (NumPy), for as many keys as finished."""
        k = len(keys)
        size = self._few if k <= self._few else self.num_envs
        padded = np.concatenate([keys, np.repeat(keys[:1], size - k, axis=0)])
        return jax.tree.map(lambda x: np.asarray(x)[:k], self._sampled(padded))

    def load(self, state: HostState) -> HostState:
        """``state`` (a restored checkpoint's, of any array type) as NumPy, with every env's
        model set to its episode's obstacle and physics."""
        state = jax.tree.map(np.asarray, state)
        draws = state.info.get("physics")
        for i in range(self.num_envs):
            draw = None if draws is None else {n: v[i] for n, v in draws.items()}
            self.physics.set_episode(i, state.info["box_half"][i], draw)
        return state

    def stored_action(self, state: HostState, action):
        """The action the replay stores for ``action`` taken in ``state``
        (:func:`episode.hold_override`, as ``LocustEnv.stored_action``)."""
        ph = self.physics
        return episode.hold_override(np.asarray(action), ph.qpos(state.physics),
                                     ph.qvel(state.physics), state.info["hold_left"], self.frame,
                                     np, state.info.get("hold_q")).astype(np.float32)

    # --- a control step ----------------------------------------------------------------------
    def advance(self, state: HostState, action) -> HostState:
        """One control step of every env (no time limit, no reset: ``LocustEnv.batch_step``)."""
        ph, frame = self.physics, self.frame
        policy_action = np.asarray(action, dtype=np.float64)
        applied = episode.applied_action(policy_action, ph.qpos(state.physics),
                                         ph.qvel(state.physics), state.info, frame, np)
        info = episode.remember_action(state.info, policy_action, np)
        out = ph.step(state.physics, state.warmstart, self._control(applied, info))
        energy, hit = self._substep_reads(out, info)
        touch_dist, _ = self.readout.touch.read(out.end_sensordata)
        touch = F.touching(self.readout.touch.geom, touch_dist, frame, np)
        snap = _rows(F.snapshot_touching(ph.qpos(out.state), ph.qvel(out.state), touch, hit,
                                         frame))
        reward, terminated, metrics, info = episode.transition(snap, info, applied, energy, frame,
                                                               self.cfg, np)
        obs = episode.observe(snap, info, frame, np, self.cfg.target_frame)
        bad = out.diverged.astype(np.float32)
        # as the MJX env: a diverged step's reward and metrics are zeroed, and it ends the episode
        metrics = {k: np.where(out.diverged, 0.0, v) for k, v in metrics.items()}
        return state.replace(physics=out.state, warmstart=out.warmstart, obs=obs,
                             reward=np.where(out.diverged, 0.0, reward),
                             done=np.maximum(terminated, bad), metrics={**metrics, "nonfinite": bad},
                             info=info)

    def _control(self, applied, info) -> np.ndarray:
        """(n, substeps, nu + 3 nmocap): the motor commands held over the step, and the task's
        obstacle and target positions (MuJoCo's mocap bodies)."""
        mocap = np.zeros((self.num_envs, self.readout.model.nmocap, 3))
        obstacle, target = self._mocap
        mocap[:, obstacle], mocap[:, target] = info["box_pos"], info["target_pos"]
        row = np.concatenate([applied, mocap.reshape(self.num_envs, -1)], axis=1)
        return np.repeat(row[:, None], self.n_substeps, axis=1)

    def _substep_reads(self, out, info):
        """(energy, hit) of the step: the actuators' work summed over the substeps in their order
        (as the twin adds them), and the largest hit flags of any substep."""
        r, frame = self.readout, self.frame
        hit = np.zeros((self.num_envs, 2), np.float32)
        # only the envs that touched the obstacle with anything but a foot are read: most do not
        near = np.flatnonzero(np.any(out.sensordata[..., self._hit_counts] > 0, axis=(1, 2)))
        if near.size:
            dist, normal_z = r.hits.read(out.sensordata[near])
            top_ok = episode.platform_top_allowed(info["task"].kind[near])[:, None, None]
            hit[near] = F.hits(r.hits.geom, dist, normal_z, top_ok, frame, np).max(axis=1)
        power = _rows(F.actuator_power(self.physics.qvel(out.substeps),
                                       out.sensordata[..., r.force], frame, np))
        power = power.sum(axis=-1) * frame.timestep
        energy = np.zeros(self.num_envs)
        for t in range(self.n_substeps):
            energy = energy + power[:, t]
        return energy.astype(np.float32), hit

    def step(self, state: HostState, action) -> HostState:
        """One control step with the training wrappers' time limit and fresh-task auto-reset."""
        steps = np.where(state.done > 0, 0.0, state.steps) + 1.0  # restarts after a done
        new = self.advance(state, action)
        limit = steps >= self.cfg.episode_steps()
        done = np.where(limit, 1.0, new.done).astype(np.float32)
        truncation = np.where(limit, 1.0 - new.done, 0.0).astype(np.float32)
        episode_return = np.where(state.done > 0, 0.0, state.episode_return) + new.reward
        # every env splits its key at every step; a finished one starts from the second half
        keys = np.asarray(self._split(new.info["rng"]))
        info = {**new.info, "rng": keys[:, 0]}
        physics, warm, obs = new.physics, new.warmstart, new.obs
        envs = np.flatnonzero(done > 0)
        if envs.size:
            qpos, qvel, lay, fresh = self._fresh_starts(keys[envs, 1])
            start, first_obs = self._begin(qpos, qvel, lay, fresh, envs)
            physics, warm, obs = _put(envs, (start, 0.0, first_obs), (physics, warm, obs))
            info = _put(envs, fresh, info)
        return new.replace(physics=physics, warmstart=warm, obs=obs, done=done, info=info,
                           steps=steps, truncation=truncation, last_obs=new.obs,
                           episode_return=episode_return)


def episode_ends(env: HostBatchEnv, act, tasks, key, episode_length: int) -> dict:
    """:func:`locust_mjx.evaluate.mjx.episode_ends` in CPU MuJoCo: one episode per task of a batched
    :class:`Task` (as many as the env has envs), ``act`` mapping the batch of observations to
    actions; per task its return, whether it hit the obstacle, and at its first done (or the
    time limit) its distance, overshoot, across, flipped, settled and nonfinite."""
    n = env.num_envs
    s = env.reset(np.asarray(jax.random.split(key, n)), tasks)

    def ends(s):
        qpos = env.physics.qpos(s.physics)
        out = {k: np.asarray(s.metrics[k], np.float64) for k in
               ("distance", "flipped", "settled", "nonfinite")}
        return {**out, "overshoot": qpos[:, 0] - s.info["target_pos"][:, 0],
                "across": qpos[:, 1] - s.info["target_pos"][:, 1]}

    ret, alive, hit = np.zeros(n), np.ones(n), np.zeros(n)
    final = {k: np.zeros(n) for k in ends(s)}
    for _ in range(episode_length):
        s = env.advance(s, np.asarray(act(s.obs)))
        ret = ret + alive * s.reward
        hit = np.maximum(hit, alive * s.metrics["obstacle_hit"])
        final = {k: np.where(alive > 0, v, final[k]) for k, v in ends(s).items()}
        alive = alive * (1.0 - s.done)
        if not np.any(alive):  # every episode has ended: the rest would change nothing
            break
    return {"return": ret, "hit": hit, **final}
