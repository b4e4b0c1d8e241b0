"""The CPU MuJoCo twin of :class:`locust_mjx.env.locust_env.LocustEnv`, and a gymnasium wrapper.

Same XML, same task sampling and initial state (the same JAX functions, evaluated once per
reset), and the same observation, stage, reward and termination code (``xp=numpy``); only the
physics is ``mujoco.mj_step`` on an ``MjData``. eval.py replays policies here.
"""

from __future__ import annotations

import gymnasium as gym
import jax
import mujoco
import numpy as np

from locust_mjx import constants as C
from locust_mjx.env import episode, physics, scene
from locust_mjx.env import features as F
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.locust_env import robot_weight, substeps


def _to_numpy(tree):
    return jax.tree.map(np.asarray, tree)


class CpuLocustEnv:
    """One robot in CPU MuJoCo. ``reset(key)`` and ``step(action)`` mirror the MJX env."""

    def __init__(self, config: EnvConfig | None = None, scene_xml=C.SCENE_XML):
        self.cfg = config or EnvConfig()
        self.model = scene.load_model(scene_xml)
        self.data = mujoco.MjData(self.model)
        self.frame = F.Frame.from_model(self.model)
        self.n_substeps = substeps(self.cfg, self.model)
        self._box_limit = scene.max_box_half(self.model)
        self._home_qpos = scene.home_qpos(self.model)
        self._nominal = physics.Nominal.of(self.model)
        self._reset_sampled = jax.jit(self._initial)
        self._reset_given = jax.jit(self._initial_with_task)
        self.info: dict = {}
        self.steps = 0
        self.applied = np.zeros(self.model.nu)
        # called with the MjData after every physics substep when set: for measurements that
        # need the substeps (locust_mjx.evaluate.traction's contact forces)
        self.on_substep = None
        self._weight = robot_weight(self.model)

    def _push_excess(self) -> float:
        """:func:`features.push_excess` of the substep just taken (MuJoCo's contact arrays)."""
        d = self.data
        c = d.contact
        if d.ncon == 0:
            return 0.0
        force = F.feet_ground_force(c.geom, c.dist, c.frame.reshape(-1, 3, 3), d.efc_force,
                                    c.efc_address, c.friction, c.dim, self.frame, np)
        return float(F.push_excess(force, self.cfg.traction_mu, self._weight, np))

    def _initial(self, key):
        return episode.sampled_start(key, self.cfg, self.frame, self._home_qpos, self.model.nv)

    def _initial_with_task(self, key, task):
        return episode.start(key, task, self.cfg, self.frame, self._home_qpos, self.model.nv)

    def reset(self, key, task=None) -> np.ndarray:
        """Start an episode: a sampled task (as the MJX env's ``reset``), or a given ``Task``
        (as its ``reset_with_task``, with the same key)."""
        out = self._reset_sampled(key) if task is None else self._reset_given(key, task)
        qpos, qvel, lay, info = _to_numpy(out)
        mujoco.mj_resetData(self.model, self.data)
        scene.apply_layout_cpu(self.model, self.data, lay, self._box_limit)
        if "physics" in info:
            physics.apply_cpu(self.model, self._nominal, info["physics"])
        self.data.qpos[:], self.data.qvel[:] = qpos, qvel
        mujoco.mj_forward(self.model, self.data)
        self.info, self.steps = info, 0
        snap = F.resting_snapshot(self.data.qpos.copy(), self.data.qvel.copy(), self.frame, np)
        return episode.observe(snap, self.info, self.frame, np, self.cfg.target_frame)

    def _snapshot(self, hit, push=None) -> F.Snapshot:
        d = self.data
        touch = F.touching(d.contact.geom.copy(), d.contact.dist.copy(), self.frame, np)
        return F.snapshot_touching(d.qpos.copy(), d.qvel.copy(), touch, hit, self.frame, push)

    def _hits(self, top_ok):
        c = self.data.contact
        return F.hits(c.geom, c.dist, c.frame[:, 2], top_ok, self.frame, np)

    def step(self, action):
        """Returns (obs, reward, terminated, truncated, metrics)."""
        policy_action = np.asarray(action, dtype=np.float64)
        action = episode.applied_action(policy_action, self.data.qpos, self.data.qvel, self.info,
                                        self.frame, np)
        self.info = episode.remember_action(self.info, policy_action, np)
        self.applied = action  # what the motors get this step (kept: a divergence zeroes ctrl)
        self.data.ctrl[:] = action
        energy, hit, push = 0.0, np.zeros(2, np.float32), 0.0
        reads_push = self.cfg.weights.traction != 0
        top_ok = episode.platform_top_allowed(self.info["task"].kind)
        good = (self.data.qpos.copy(), self.data.qvel.copy(), self.data.time)
        for _ in range(self.n_substeps):  # hits after every substep, as the MJX env reads them
            mujoco.mj_step(self.model, self.data)
            energy += F.actuator_power(self.data.qvel, self.data.actuator_force, self.frame,
                                       np).sum() * self.frame.timestep
            hit = np.maximum(hit, self._hits(top_ok))
            if reads_push:
                push += self._push_excess() / self.n_substeps
            if self.on_substep is not None:
                self.on_substep(self.data)
        finite = bool(np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))
                      and not self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        if not finite:  # MuJoCo may have reset itself: put back the last good state
            self.data.qpos[:], self.data.qvel[:], self.data.time = good
            mujoco.mj_forward(self.model, self.data)
        snap = self._snapshot(hit, np.float32(push))
        reward, terminated, metrics, self.info = episode.transition(
            snap, self.info, action, np.float32(energy), self.frame, self.cfg, np)
        obs = episode.observe(snap, self.info, self.frame, np, self.cfg.target_frame)
        self.steps += 1
        metrics = {k: float(v) for k, v in metrics.items()}
        metrics["nonfinite"] = float(not finite)
        if not finite:
            reward, terminated = 0.0, 1.0
            metrics = {k: (0.0 if k.startswith("reward/") else v) for k, v in metrics.items()}
        truncated = (not terminated) and self.steps >= self.cfg.episode_steps()
        return obs, float(reward), bool(terminated), bool(truncated), metrics


class LocustGymEnv(gym.Env):
    """gymnasium.Env over the CPU twin (observation and action spaces as float32 boxes)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None):
        self.twin = CpuLocustEnv(config)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (F.OBS_SIZE,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.twin.model.nu,), np.float32)
        self.render_mode = render_mode
        self._renderer = None

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
        return self.twin.reset(key), {}

    def step(self, action):
        obs, reward, terminated, truncated, metrics = self.twin.step(action)
        return obs, reward, terminated, truncated, metrics

    def render(self):
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.twin.model, 240, 320)
        self._renderer.update_scene(self.twin.data, camera="side")
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
