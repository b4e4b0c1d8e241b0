"""The MJX jumping environment, with the MuJoCo Playground / brax contract.

``reset(key) -> State`` and ``step(state, action) -> State``, both jit- and vmap-able. A State
holds ``data`` (mjx.Data), ``obs``, ``reward``, ``done``, ``metrics`` and ``info``. The time
limit is not applied here: :func:`locust_mjx.wrappers.wrap_for_training` adds it as a
truncation, and the auto-reset that starts a fresh random task.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from brax.envs.base import Env
from flax import struct
from mujoco import mjx

from locust_mjx import constants as C
from locust_mjx import episode, scene
from locust_mjx import features as F
from locust_mjx.config import EnvConfig


@struct.dataclass
class State:
    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


def substeps(cfg: EnvConfig, model: mujoco.MjModel) -> int:
    n = cfg.control_dt / model.opt.timestep
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        raise ValueError(f"EnvConfig.control_dt = {cfg.control_dt} s is not a whole number of "
                         f"physics timesteps ({model.opt.timestep} s)")
    return int(round(n))


def mjx_contacts(data: mjx.Data):
    """(geom pairs, distances) of every collision candidate in an mjx.Data."""
    contact = data._impl.contact  # MJX 3.x keeps the fixed-size contact arrays on the JAX impl
    return contact.geom, contact.dist


class LocustEnv(Env):
    """Jump (or walk) to a target; one compiled model for every task in a batch."""

    def __init__(self, config: EnvConfig | None = None, scene_xml=C.SCENE_XML):
        self.cfg = config or EnvConfig()
        self.mj_model = scene.load_model(scene_xml)
        self.mjx_model = mjx.put_model(self.mj_model)
        self.frame = F.Frame.from_model(self.mj_model)
        self.n_substeps = substeps(self.cfg, self.mj_model)
        self._box_geom = scene.obstacle_geom_id(self.mj_model)
        self._mocap = scene.mocap_ids(self.mj_model)
        self._home_qpos = scene.home_qpos(self.mj_model)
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
        """Start an episode of a given :class:`~locust_mjx.tasks.Task` (evaluation grids)."""
        k_init, k_next = jax.random.split(rng)
        qpos, qvel, lay = episode.initial_state(k_init, task, self.cfg, self.frame,
                                                self._home_qpos, self.mj_model.nv)
        data = mjx.make_data(self.mjx_model)
        data = data.replace(qpos=qpos, qvel=qvel,
                            mocap_pos=scene.place_mocap(data.mocap_pos, self._mocap, lay))
        info = episode.initial_info(k_next, task, lay, qpos, self.cfg.hold_steps)
        snap = F.resting_snapshot(qpos, qvel, self.frame, jnp)
        obs = episode.observe(snap, info, self.frame, jnp)
        _, _, metrics, _ = episode.transition(snap, info, jnp.zeros(9), jnp.float32(0), self.frame,
                                              self.cfg, jnp)
        metrics = jax.tree.map(jnp.zeros_like, metrics)
        zero = jnp.float32(0)
        return State(data=data, obs=obs, reward=zero, done=zero,
                     metrics={**metrics, "nonfinite": zero}, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = episode.applied_action(action, state.data.qpos, state.data.qvel, state.info,
                                        self.frame, jnp)
        model = scene.with_box_size(self.mjx_model, self._box_geom, state.info["box_half"])

        def physics(data, _):
            data = mjx.step(model, data)
            power = F.actuator_power(data.qvel, data.actuator_force, self.frame, jnp)
            return data, jnp.sum(power) * self.frame.timestep

        data, energy = jax.lax.scan(physics, state.data.replace(ctrl=action), None,
                                    length=self.n_substeps)
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        # a diverged state is replaced by the last good one, so nothing non-finite leaves here
        data = jax.tree.map(lambda new, old: jnp.where(finite, new, old), data, state.data)
        geom, dist = mjx_contacts(data)
        snap = F.snapshot(data.qpos, data.qvel, geom, dist, self.frame, jnp)
        reward, terminated, metrics, info = episode.transition(
            snap, state.info, action, jnp.sum(energy), self.frame, self.cfg, jnp)
        obs = episode.observe(snap, info, self.frame, jnp)
        bad = 1.0 - finite.astype(jnp.float32)
        # keep any metric a wrapper added (brax's EvalWrapper adds 'reward')
        metrics = {**state.metrics, **jax.tree.map(lambda x: jnp.where(finite, x, 0.0), metrics),
                   "nonfinite": bad}
        return state.replace(data=data, obs=obs, reward=jnp.where(finite, reward, 0.0),
                             done=jnp.maximum(terminated, bad), metrics=metrics, info=info)
