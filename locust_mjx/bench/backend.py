"""MJX's physics back ends on the jump scene: JAX (``impl='jax'``, what the env steps) against
Warp (``impl='warp'``, which needs warp-lang; it is meant for NVIDIA GPUs).

Every back end replays the same open-loop controls: the scripted jump (``scripted.py``) recorded
in CPU MuJoCo, settling included; JAX keeps the env's contact cap (``EnvConfig.max_contacts``).
Speed: a batch of envs, each started with its own small velocity noise, steps a window of those
controls in one jitted scan (physics steps/s, no rewards or observations: the physics alone).
Accuracy: one env replays the whole recording, and its torso path is compared with CPU MuJoCo's
(float64, closed loop) at the CPU's touch-down, with the largest loop-closure gap of the replay.
A back end other than the first (the reference of the ratios) that fails here, e.g. Warp
without warp-lang, is a row that says why; the first one's failure is raised.
"""

from __future__ import annotations

from importlib.metadata import version
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from locust_mjx import constants as C
from locust_mjx.bench.common import aot_compile, best_seconds, impl_rows
from locust_mjx.env import scene
from locust_mjx.env.batch import make_one, put_model, shared_leaves, vmap_over
from locust_mjx.env.config import EnvConfig
from locust_mjx.robot.model import loop_gaps
from locust_mjx.robot.scripted import run_scripted_jump

QVEL_NOISE = 0.01  # rad/s or m/s: enough that the batch's envs do not step in lockstep


class Recording(NamedTuple):
    """The scripted jump in CPU MuJoCo, one row per physics step."""

    ctrl: np.ndarray
    """(T, nu) the controls applied"""
    torso: np.ndarray
    """(T, 3) torso position after each step"""
    push_step: int
    """index of the first step of the push (the settling steps come before it)"""
    landing_step: int
    """index of the first touch-down after the flight"""


def record_jump(model: mujoco.MjModel) -> Recording:
    ctrl, torso = [], []

    def keep(data):
        ctrl.append(data.ctrl.copy())
        torso.append(data.qpos[:3].copy())

    jump = run_scripted_jump(model, mujoco.MjData(model), on_step=keep)
    push = jump["settle_steps"]
    # touch-down is reported as the time after the step that made it, counted from the push
    landing = push + int(round((jump["takeoff_time"] + jump["flight_time"]) / model.opt.timestep)) - 1
    return Recording(np.asarray(ctrl, np.float32), np.asarray(torso), push, landing)


def put(model: mujoco.MjModel, impl: str, worlds: int = 1):
    """(mjx.Model, one mjx.Data at ``home``) for ``impl``, sized for ``worlds`` envs (Warp's
    contact buffer is shared by the batch)."""
    mx = put_model(model, impl)
    data = make_one(model, mx, impl, worlds)
    home = model.key(C.HOME_KEY).id
    return mx, data.replace(qpos=jnp.asarray(model.key_qpos[home], jnp.float32))


def replay(mx, ctrl: jax.Array):
    """A function data -> (data, (xpos, xmat) per step) over ``ctrl`` (T, nu), for one env."""

    def run(data):
        def body(d, u):
            d = mjx.step(mx, d.replace(ctrl=u))
            return d, (d.xpos, d.xmat)

        return jax.lax.scan(body, data, ctrl)

    return run


def batch(data, n_envs: int, key: jax.Array):
    """``n_envs`` copies of one mjx.Data, each with its own small velocity noise."""
    leaves, treedef = jax.tree.flatten(data)
    leaves = [x if shared else jnp.broadcast_to(x, (n_envs, *x.shape))
              for x, shared in zip(leaves, shared_leaves(data), strict=True)]
    many = treedef.unflatten(leaves)
    noise = QVEL_NOISE * jax.random.normal(key, (n_envs, data.qvel.shape[-1]))
    return many.replace(qvel=many.qvel + noise)


def batched_replay(mx, ctrl: jax.Array):
    """A function batched data -> batched data stepping every env through ``ctrl``."""

    def run(many):
        def body(d, u):
            d = d.replace(ctrl=jnp.broadcast_to(u, d.ctrl.shape))
            return vmap_over(lambda one: mjx.step(mx, one), d), ()

        return jax.lax.scan(body, many, ctrl)[0]

    return run


def accuracy(model: mujoco.MjModel, rec: Recording, mx, data) -> dict:
    _, (xpos, xmat) = jax.jit(replay(mx, jnp.asarray(rec.ctrl)))(data)
    xpos, xmat = np.asarray(xpos, np.float64), np.asarray(xmat, np.float64)
    torso = xpos[:, model.body(C.TORSO).id]
    if not np.all(np.isfinite(torso)):
        raise FloatingPointError("the replay of the scripted jump diverged")
    at = rec.landing_step
    return {"distance_change_cm": 100 * (torso[at, 0] - rec.torso[at, 0]),
            "height_change_cm": 100 * (torso[at, 2] - rec.torso[at, 2]),
            "apex_change_cm": 100 * (torso[:, 2].max() - rec.torso[:, 2].max()),
            "max_loop_residual_mm": 1000 * float(loop_gaps(model, xpos, xmat).max())}


def speed(rec: Recording, mx, data, n_envs: int, steps: int, repeats: int) -> dict:
    # the window starts at the push: contacts, flight and landing, not the quiet settling
    ctrl = jnp.asarray(rec.ctrl[rec.push_step:rec.push_step + steps])
    many = batch(data, n_envs, jax.random.PRNGKey(0))
    run, compile_s = aot_compile(jax.jit(batched_replay(mx, ctrl)), many)
    out = jax.block_until_ready(run(many))  # warm-up
    if not np.all(np.isfinite(np.asarray(out.qpos))):
        raise FloatingPointError(f"the batch of {n_envs} envs diverged")
    best = best_seconds(lambda: run(many), repeats)
    return {"envs": n_envs, "physics_steps": int(ctrl.shape[0]),
            "physics_steps_per_s": n_envs * int(ctrl.shape[0]) / best, "compile_s": compile_s}


def impl_model(impl: str) -> mujoco.MjModel:
    """The scene as the env steps it under ``impl``: JAX with the env's contact cap
    (EnvConfig.max_contacts), Warp with its own broadphase."""
    return scene.load_model(max_contacts=EnvConfig().max_contacts if impl == "jax" else None)


def backend_row(rec: Recording, impl: str, n_envs: int, steps: int, repeats: int) -> dict:
    model = impl_model(impl)
    mx, data = put(model, impl, worlds=n_envs)
    row = {"impl": impl, **({"warp_lang": version("warp-lang")} if impl == "warp" else {}),
           **speed(rec, mx, data, n_envs, steps, repeats)}
    return {**row, **accuracy(model, rec, *put(model, impl))}


def print_row(r: dict) -> None:
    print(f"  backend {r['impl']:<6} " + (f"failed: {r['failed']}" if "failed" in r else
          f"{r['physics_steps_per_s']:>12,.0f} physics steps/s, jump "
          f"{r['distance_change_cm']:+.3f} cm vs CPU, loop {r['max_loop_residual_mm']:.3f} mm"),
          flush=True)


def backend_section(impls: list[str], n_envs: int, steps: int, repeats: int) -> list[dict]:
    rec = record_jump(scene.load_model())
    return impl_rows(impls, lambda impl: backend_row(rec, impl, n_envs, steps, repeats),
                     print_row, {"speed_vs_first": "physics_steps_per_s"})
