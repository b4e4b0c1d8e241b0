"""(b) CPU MuJoCo (C) on the same model and task: ``mujoco.rollout`` on one thread and on every
core, and the CPU twin env (Python, one thread) that eval.py and SB3 use.

The rollouts start from the twin's own resets (task layout, noisy initial pose), hold a random
action in [-0.3, 0.3] for each control step as the MJX env does, and carry the task's mocap
positions in the control vector; they do not reset after a fall, so they measure physics only.
"""

from __future__ import annotations

import copy
import time

import jax
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from locust_mjx.env.config import EnvConfig
from locust_mjx.env.cpu_env import CpuLocustEnv

CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_MOCAP_POS.value
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
DISTINCT_TASKS = 16  # models with their own obstacle size; rollouts cycle through them


def rollout_batch(n_rollouts: int, control_steps: int, seed: int = 0):
    """(models, initial states, controls, substeps) for ``n_rollouts`` trajectories."""
    twin = CpuLocustEnv(EnvConfig())
    models, states, mocaps = [], [], []
    for i in range(min(n_rollouts, DISTINCT_TASKS)):
        twin.reset(jax.random.PRNGKey(seed + i))
        models.append(copy.deepcopy(twin.model))  # reset resizes the obstacle in place
        state = np.empty(mujoco.mj_stateSize(twin.model, STATE_SPEC))
        mujoco.mj_getState(twin.model, twin.data, state, STATE_SPEC)
        states.append(state)
        mocaps.append(twin.data.mocap_pos.ravel().copy())
    idx = np.arange(n_rollouts) % len(models)
    nstep = control_steps * twin.n_substeps
    actions = 0.3 * np.random.default_rng(seed).uniform(-1, 1, (n_rollouts, control_steps, twin.model.nu))
    ctrl = np.repeat(actions, twin.n_substeps, axis=1)
    mocap = np.broadcast_to(np.stack(mocaps)[idx][:, None, :], (n_rollouts, nstep, mocaps[0].size))
    control = np.concatenate([ctrl, mocap], axis=-1)
    if control.shape[-1] != mujoco.mj_stateSize(twin.model, CONTROL_SPEC):
        raise ValueError("control vector layout does not match mjSTATE_CTRL | mjSTATE_MOCAP_POS")
    return [models[i] for i in idx], np.stack(states)[idx], control, twin.n_substeps


def rollout_rate(batch, threads: int, repeats: int) -> dict:
    models, state0, control, substeps = batch
    n, nstep = control.shape[:2]
    datas = [mujoco.MjData(models[0]) for _ in range(threads)]
    out = np.empty((n, nstep, state0.shape[-1]))  # reused, so timing excludes allocation
    with mj_rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        def call():
            pool.rollout(models, datas, state0, control, control_spec=CONTROL_SPEC, state=out)

        call()  # warm-up: thread start, first touch of the output
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            call()
            best = min(best, time.perf_counter() - t0)
    if not np.all(np.isfinite(out)):
        raise FloatingPointError("mujoco.rollout produced a non-finite state")
    rate = n * nstep / best
    return {"threads": threads, "rollouts": n, "physics_steps_per_s": rate,
            "env_steps_per_s": rate / substeps}


def cpu_twin_rate(seconds: float) -> dict:
    twin = CpuLocustEnv(EnvConfig())
    rng = np.random.default_rng(0)
    twin.reset(jax.random.PRNGKey(0))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, terminated, truncated, _ = twin.step(0.3 * rng.uniform(-1, 1, twin.model.nu))
        n += 1
        if terminated or truncated:
            twin.reset(jax.random.PRNGKey(n))
    rate = n / (time.perf_counter() - t0)
    return {"env_steps_per_s": rate, "physics_steps_per_s": rate * twin.n_substeps}


def cpu_section(threads: int, rollouts_per_thread: int, control_steps: int, repeats: int,
                twin_seconds: float) -> dict:
    batch = rollout_batch(threads * rollouts_per_thread, control_steps)
    one, many = rollout_rate(batch, 1, repeats), rollout_rate(batch, threads, repeats)
    return {"rollout_one_thread": one, "rollout_all_cores": many, "twin": cpu_twin_rate(twin_seconds)}
