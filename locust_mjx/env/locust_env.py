"""The MJX jumping environment, with the MuJoCo Playground / brax contract.

``reset(key) -> State`` and ``step(state, action) -> State``, both jit- and vmap-able. A State
holds ``data`` (mjx.Data), ``obs``, ``reward``, ``done``, ``metrics`` and ``info``. The time
limit is not applied here: :func:`locust_mjx.env.wrappers.wrap_for_training` adds it as a
truncation, and the auto-reset that starts a fresh random task.

``batch_reset(keys)`` and ``batch_step(state, actions)`` do the same for a batch under either
MJX back end (``EnvConfig.impl``): under JAX they are the vmapped one-env functions; under Warp,
whose Data is made for a whole batch (:mod:`locust_mjx.env.batch`), they are the only way in.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from brax.envs.base import Env
from flax import struct
from mujoco import mjx

from locust_mjx import constants as C
from locust_mjx.env import batch as B
from locust_mjx.env import episode, physics, scene
from locust_mjx.env import features as F
from locust_mjx.env.config import AUTO_IMPL, CPU_IMPL, EnvConfig
from locust_mjx.robot.model import total_mass


@struct.dataclass
class State:
    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


def robot_weight(model: mujoco.MjModel) -> float:
    """The robot's weight as compiled, N: the traction term's unit of force."""
    return total_mass(model) * float(-model.opt.gravity[2])


def substeps(cfg: EnvConfig, model: mujoco.MjModel) -> int:
    n = cfg.control_dt / model.opt.timestep
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        raise ValueError(f"EnvConfig.control_dt = {cfg.control_dt} s is not a whole number of "
                         f"physics timesteps ({model.opt.timestep} s)")
    return int(round(n))


class LocustEnv(Env):
    """Jump (or walk) to a target; one compiled model for every task in a batch."""

    def __init__(self, config: EnvConfig | None = None, scene_xml=C.SCENE_XML):
        self.cfg = config or EnvConfig()
        if self.cfg.impl in (CPU_IMPL, AUTO_IMPL):  # the MJX env of a CPU MuJoCo run (evaluation)
            self.cfg = dataclasses.replace(self.cfg, impl="jax")
        B.require_impl(self.cfg.impl)
        self.mj_model = scene.load_model(
            scene_xml, self.cfg.max_contacts if self.cfg.impl == "jax" else None)
        self.mjx_model = B.put_model(self.mj_model, self.cfg.impl)
        self._warp_template = (B.WarpTemplate(self.mj_model, self.mjx_model)
                               if self.cfg.impl == "warp" else None)
        self.frame = F.Frame.from_model(self.mj_model)
        self.n_substeps = substeps(self.cfg, self.mj_model)
        self._box_geom = scene.obstacle_geom_id(self.mj_model)
        self._nominal = physics.Nominal.of(self.mj_model)
        self._mocap = scene.mocap_ids(self.mj_model)
        self._home_qpos = scene.home_qpos(self.mj_model)
        self._weight = robot_weight(self.mj_model)
        scene.check_box_fits(scene.layout(scene.UP, 1.0, self.cfg.tasks.height[1], 0.0, 0.0).box_half,
                             scene.max_box_half(self.mj_model))

    # --- brax Env interface -----------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return F.OBS_SIZE

    @property
    def action_size(self) -> int:
        return self.mj_model.nu

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.cfg.control_dt

    def reset(self, rng: jax.Array) -> State:
        k_task, k_rest = jax.random.split(rng)
        return self.reset_with_task(k_rest, episode.choose_task(k_task, self.cfg))

    def reset_with_task(self, rng: jax.Array, task) -> State:
        """Start an episode of a given :class:`~locust_mjx.env.tasks.Task` (evaluation grids).
        One env, under JAX only: a batch under either back end is :meth:`batch_reset`'s."""
        self._require_jax("reset_with_task")
        data = mjx.make_data(self.mjx_model)
        start = self._start(rng, task, data.mocap_pos)
        return start.replace(data=data.replace(**start.data))

    def step(self, state: State, action: jax.Array) -> State:
        """One control step of one env, under JAX only (:meth:`batch_step` for a batch)."""
        self._require_jax("step")
        return self._advance(state, action)

    # --- a batch of envs (either back end) ------------------------------------------------
    def batch_reset(self, keys: jax.Array, tasks=None) -> State:
        """Start a batch of episodes, one per key: random tasks, or the batched ``tasks``."""
        if self.cfg.impl == "jax":
            return (jax.vmap(self.reset)(keys) if tasks is None
                    else jax.vmap(self.reset_with_task)(keys, tasks))
        if tasks is None:  # as reset() splits its key
            k = jax.vmap(jax.random.split)(keys)
            keys, tasks = k[:, 1], jax.vmap(episode.choose_task, in_axes=(0, None))(k[:, 0], self.cfg)
        fresh = self._warp_template.batch(keys.shape[0])
        start = jax.vmap(self._start)(keys, tasks, fresh.mocap_pos)
        return start.replace(data=fresh.replace(**start.data))

    def batch_step(self, state: State, action: jax.Array) -> State:
        """One control step of every env of a batch."""
        if self.cfg.impl == "jax":
            return jax.vmap(self.step)(state, action)
        applied = jax.vmap(self._applied_action)(state, action)
        state = state.replace(info=episode.remember_action(state.info, action, jnp))
        action = applied
        top_ok = episode.platform_top_allowed(state.info["task"].kind)
        # each env's obstacle and physics: the model fields they change become batched under
        # the vmap, which MJX's Warp calls take as per-world model fields
        per_env = {k: state.info[k] for k in ("box_half", "physics") if k in state.info}

        def substep(data, _):
            data = B.vmap_over(lambda d, info: mjx.step(self._model_for(info), d), data, per_env)
            return data, (jax.vmap(self._power)(data.qvel, data.actuator_force),
                          B.warp_hits(data, top_ok, self.frame))

        data, (energy, hit) = jax.lax.scan(substep, state.data.replace(ctrl=action), None,
                                           length=self.n_substeps)
        finite = jnp.all(jnp.isfinite(data.qpos), axis=1) & jnp.all(jnp.isfinite(data.qvel), axis=1)
        data = B.select(finite, data, state.data)
        touch = B.warp_touching(data, action.shape[0], self.frame)
        return jax.vmap(self._finish)(state, data.qpos, data.qvel, touch, jnp.max(hit, axis=0),
                                      action, jnp.sum(energy, axis=0), finite).replace(data=data)

    # --- one env's pieces ------------------------------------------------------------------
    def _require_jax(self, what: str) -> None:
        if self.cfg.impl != "jax":
            raise ValueError(f"LocustEnv.{what} steps one env, which impl={self.cfg.impl!r} "
                             "cannot (its Data is made for a whole batch): use batch_reset and "
                             "batch_step, or the training wrappers")

    def _start(self, rng, task, mocap_pos) -> State:
        """An episode's first State, whose ``data`` is only the fields a start sets (qpos, qvel,
        mocap_pos), for the caller to put into its mjx.Data."""
        qpos, qvel, lay, info = episode.start(rng, task, self.cfg, self.frame, self._home_qpos,
                                              self.mj_model.nv)
        fields = {"qpos": qpos, "qvel": qvel,
                  "mocap_pos": scene.place_mocap(mocap_pos, self._mocap, lay)}
        snap = F.resting_snapshot(qpos, qvel, self.frame, jnp)
        obs = episode.observe(snap, info, self.frame, jnp, self.cfg.target_frame)
        _, _, metrics, _ = episode.transition(snap, info, jnp.zeros(9), jnp.float32(0), self.frame,
                                              self.cfg, jnp)
        metrics = jax.tree.map(jnp.zeros_like, metrics)
        zero = jnp.float32(0)
        return State(data=fields, obs=obs, reward=zero, done=zero,
                     metrics={**metrics, "nonfinite": zero}, info=info)

    def stored_action(self, state: State, action):
        """The action the replay stores for ``action`` taken in ``state``, a batch (the
        training wrappers' state) or one env: the policy's, or the hold's on a held step
        (:func:`episode.hold_override`)."""
        return episode.hold_override(action, state.data.qpos, state.data.qvel,
                                     state.info["hold_left"], self.frame, jnp,
                                     state.info.get("hold_q"))

    def _applied_action(self, state: State, action):
        return episode.applied_action(action, state.data.qpos, state.data.qvel, state.info,
                                      self.frame, jnp)

    def _model_for(self, info: dict):
        """This env's model: its obstacle's size, and its episode's physics where randomised."""
        model = scene.with_box_size(self.mjx_model, self._box_geom, info["box_half"])
        if "physics" in info:
            model = physics.apply_mjx(model, self._nominal, info["physics"])
        return model

    def _power(self, qvel, actuator_force):
        return jnp.sum(F.actuator_power(qvel, actuator_force, self.frame, jnp)) * self.frame.timestep

    def _advance(self, state: State, action: jax.Array) -> State:
        applied = self._applied_action(state, action)
        state = state.replace(info=episode.remember_action(state.info, action, jnp))
        action, model = applied, self._model_for(state.info)
        top_ok = episode.platform_top_allowed(state.info["task"].kind)

        def substep(data, _):
            data = mjx.step(model, data)
            c = data._impl.contact  # noqa: SLF001  (MJX 3.x keeps the contact arrays on the impl)
            return data, (self._power(data.qvel, data.actuator_force),
                          F.hits(c.geom, c.dist, c.frame[:, 0, 2], top_ok, self.frame, jnp),
                          self._push_excess(data))

        # hits are read after every physics substep, so that a graze between two control steps
        # counts; the feet and stage only need the step's end
        data, (energy, hit, push) = jax.lax.scan(substep, state.data.replace(ctrl=action), None,
                                                 length=self.n_substeps)
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        # a diverged state is replaced by the last good one, so nothing non-finite leaves here
        data = jax.tree.map(lambda new, old: jnp.where(finite, new, old), data, state.data)
        contact = data._impl.contact  # noqa: SLF001  (MJX 3.x keeps the contact arrays on the impl)
        touch = F.touching(contact.geom, contact.dist, self.frame, jnp)
        return self._finish(state, data.qpos, data.qvel, touch, jnp.max(hit, axis=0), action,
                            jnp.sum(energy), finite, jnp.mean(push)).replace(data=data)

    def _push_excess(self, data):
        """:func:`features.push_excess` of the substep just taken; 0 where the reward does not
        read it (the term's weight 0), so that other configs compile no contact forces."""
        if self.cfg.weights.traction == 0:
            return jnp.float32(0)
        c = data._impl.contact  # noqa: SLF001
        force = F.feet_ground_force(c.geom, c.dist, c.frame, data._impl.efc_force,  # noqa: SLF001
                                    c.efc_address, c.friction, c.dim, self.frame, jnp)
        return F.push_excess(force, self.cfg.traction_mu, self._weight, jnp)

    def _finish(self, state: State, qpos, qvel, touch, hit, action, energy, finite,
                push=None) -> State:
        """Stage, reward, termination, observation and metrics once the physics has stepped
        (``state.data`` is left for the caller to replace)."""
        snap = F.snapshot_touching(qpos, qvel, touch, hit, self.frame, push)
        reward, terminated, metrics, info = episode.transition(snap, state.info, action, energy,
                                                               self.frame, self.cfg, jnp)
        obs = episode.observe(snap, info, self.frame, jnp, self.cfg.target_frame)
        bad = 1.0 - finite.astype(jnp.float32)
        # keep any metric a wrapper added (brax's EvalWrapper adds 'reward')
        metrics = {**state.metrics, **jax.tree.map(lambda x: jnp.where(finite, x, 0.0), metrics),
                   "nonfinite": bad}
        return state.replace(obs=obs, reward=jnp.where(finite, reward, 0.0),
                             done=jnp.maximum(terminated, bad), metrics=metrics, info=info)
