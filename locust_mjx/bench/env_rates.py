"""(a) the batched MJX env as training steps it, (e) the compile times of its reset and step, and
the cost of the training presets' physics randomisation (per-env model fields) beside the model
as compiled.

An env step is one control step (``control_dt``, 10 physics steps by default) with the training
wrappers (time limit, fresh-task auto-reset) and uniform random actions in [-0.3, 0.3].
"""

from __future__ import annotations

import jax
import numpy as np

from locust_mjx.bench.common import aot_compile, best_seconds, bytes_in_use
from locust_mjx.env.config import TRAIN_PHYSICS, EnvConfig
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.wrappers import wrap_for_training


def random_rollout(wrapped, n_envs: int, action_size: int, steps: int):
    """A function (state, key) -> state that scans ``steps`` random-action env steps."""

    def rollout(state, key):
        def body(carry, k):
            action = 0.3 * jax.random.uniform(k, (n_envs, action_size), minval=-1, maxval=1)
            return wrapped.step(carry, action), ()

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    return rollout


def mjx_row(env: LocustEnv, n_envs: int, steps: int, repeats: int) -> dict:
    wrapped = wrap_for_training(env, episode_length=env.cfg.episode_steps())
    keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
    reset, reset_s = aot_compile(jax.jit(wrapped.reset), keys)
    before = bytes_in_use()
    state = jax.block_until_ready(reset(keys))
    after = bytes_in_use()
    rollout, step_s = aot_compile(jax.jit(random_rollout(wrapped, n_envs, env.action_size, steps)),
                                  state, jax.random.PRNGKey(1))
    state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(1)))  # warm-up
    holder = {"state": state}
    keys = iter(jax.random.split(jax.random.PRNGKey(2), repeats))

    def call():
        holder["state"] = rollout(holder["state"], next(keys))
        return holder["state"]

    best = best_seconds(call, repeats)
    if not np.all(np.isfinite(np.asarray(holder["state"].obs))):
        raise FloatingPointError(f"MJX env at {n_envs} envs produced non-finite observations")
    rate = n_envs * steps / best
    return {"envs": n_envs, "env_steps_per_s": rate, "physics_steps_per_s": rate * env.n_substeps,
            "reset_compile_s": reset_s, "step_compile_s": step_s,
            "state_bytes_per_env_measured": None if before is None else (after - before) / n_envs}


def mjx_section(env: LocustEnv, envs: list[int], steps: int, repeats: int) -> list[dict]:
    rows = []
    for n in envs:
        rows.append(mjx_row(env, n, steps, repeats))
        print(f"  mjx {n:>6} envs: {rows[-1]['physics_steps_per_s']:,.0f} physics steps/s", flush=True)
    return rows


def randomisation_section(envs: list[int], steps: int, repeats: int) -> list[dict]:
    """At each batch size, the env with the presets' randomised physics (``TRAIN_PHYSICS``: each
    env its own masses, friction, gains, damping, armature and latency) and with the model as
    compiled, one after the other in this process: the ratio is the randomisation's cost."""
    fixed_env, randomised_env = LocustEnv(EnvConfig()), LocustEnv(EnvConfig(physics=TRAIN_PHYSICS))
    rows = []
    for n in envs:
        fixed = mjx_row(fixed_env, n, steps, repeats)
        randomised = mjx_row(randomised_env, n, steps, repeats)
        rows.append({"envs": n, "fixed_env_steps_per_s": fixed["env_steps_per_s"],
                     "randomised_env_steps_per_s": randomised["env_steps_per_s"],
                     "randomised_vs_fixed": randomised["env_steps_per_s"] / fixed["env_steps_per_s"],
                     "fixed_step_compile_s": fixed["step_compile_s"],
                     "randomised_step_compile_s": randomised["step_compile_s"]})
        print(f"  randomisation {n:>6} envs: {rows[-1]['randomised_env_steps_per_s']:,.0f} env "
              f"steps/s randomised, {rows[-1]['fixed_env_steps_per_s']:,.0f} fixed "
              f"(x {rows[-1]['randomised_vs_fixed']:.2f})", flush=True)
    return rows
