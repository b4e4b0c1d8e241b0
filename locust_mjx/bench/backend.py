"""MJX's physics back ends on the jump scene: JAX (``impl='jax'``, what the env steps) against
Warp (``impl='warp'``: NVIDIA GPUs, with warp-lang installed).

Every back end replays the same open-loop controls: the scripted jump (``scripted.py``) recorded
in CPU MuJoCo, settling included. Speed: a batch of envs, each started with its own small
velocity noise, steps a window of those controls in one jitted scan (physics steps/s, no
rewards or observations: the physics alone). Accuracy: one env replays the whole recording, and
its torso path is compared with CPU MuJoCo's (float64, closed loop) at the CPU's touch-down, with
the largest loop-closure gap of the replay. A back end that cannot run here (Warp without a GPU
or without warp-lang) is a row that says why.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from locust_mjx import constants as C
from locust_mjx import scene
from locust_mjx.bench.common import aot_compile, best_seconds
from locust_mjx.robot import loop_gaps
from locust_mjx.scripted import SETTLE_S, run_scripted_jump

# Warp allocates contacts and constraint rows up front. The scripted jump peaks at 8 contacts and
# 45 rows (CPU MuJoCo); these leave room for the noisy batch. Rows: 4 connects x 3, and 4 per
# pyramidal contact.
WARP_CONTACTS = 24
WARP_ROWS = 12 + 4 * WARP_CONTACTS
QVEL_NOISE = 0.01  # rad/s or m/s: enough that the batch's envs do not step in lockstep


class Recording(NamedTuple):
    """The scripted jump in CPU MuJoCo, one row per physics step."""

    ctrl: np.ndarray
    """(T, nu) the controls applied"""
    torso: np.ndarray
    """(T, 3) torso position after each step"""
    landing_step: int
    """index of the first touch-down after the flight"""
    start_x: float
    """torso x when the push begins"""


def record_jump(model: mujoco.MjModel) -> Recording:
    ctrl, torso = [], []

    def keep(data):
        ctrl.append(data.ctrl.copy())
        torso.append(data.qpos[:3].copy())

    jump = run_scripted_jump(model, mujoco.MjData(model), on_step=keep)
    settle = int(round(SETTLE_S / model.opt.timestep))
    landing = settle + int(round((jump["takeoff_time"] + jump["flight_time"]) / model.opt.timestep))
    return Recording(np.asarray(ctrl, np.float32), np.asarray(torso), landing - 1,
                     float(torso[settle - 1][0]))


def put(model: mujoco.MjModel, impl: str):
    """(mjx.Model, one mjx.Data at ``home``) for ``impl``."""
    mx = mjx.put_model(model, impl=impl)
    extra = {"naconmax": WARP_CONTACTS, "njmax": WARP_ROWS} if impl == "warp" else {}
    data = mjx.make_data(model if impl == "warp" else mx, impl=impl, **extra)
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


def batch_axes(data):
    """vmap axes of an mjx.Data: 0, except the Warp fields that every world shares (None)."""
    shared = {}
    if getattr(data.impl, "value", data.impl) == "warp":
        from mujoco.mjx.warp import types as warp_types  # noqa: PLC0415  (Warp only)
        shared = {k for k, batched in warp_types._BATCH_DIM["Data"].items() if not batched}  # noqa: SLF001
    return jax.tree_util.tree_map_with_path(
        lambda path, _: None if getattr(path[-1], "name", None) in shared else 0, data)


def batch(data, n_envs: int, key: jax.Array):
    """``n_envs`` copies of one mjx.Data, each with its own small velocity noise."""
    many = jax.tree.map(lambda x, a: x if a is None else jnp.broadcast_to(x, (n_envs, *x.shape)),
                        data, batch_axes(data), is_leaf=lambda x: x is None)
    noise = QVEL_NOISE * jax.random.normal(key, (n_envs, data.qvel.shape[-1]))
    return many.replace(qvel=many.qvel + noise)


def batched_replay(mx, ctrl: jax.Array, axes):
    """A function batched data -> batched data stepping every env through ``ctrl``."""
    step = jax.vmap(mjx.step, in_axes=(None, axes), out_axes=axes)

    def run(data):
        def body(d, u):
            return step(mx, d.replace(ctrl=jnp.broadcast_to(u, d.ctrl.shape))), ()

        return jax.lax.scan(body, data, ctrl)[0]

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
    start = int(round(SETTLE_S / mx.opt.timestep))
    ctrl = jnp.asarray(rec.ctrl[start:start + steps])
    many = batch(data, n_envs, jax.random.PRNGKey(0))
    run, compile_s = aot_compile(jax.jit(batched_replay(mx, ctrl, batch_axes(data))), many)
    out = jax.block_until_ready(run(many))  # warm-up
    if not np.all(np.isfinite(np.asarray(out.qpos))):
        raise FloatingPointError(f"the batch of {n_envs} envs diverged")
    best = best_seconds(lambda: run(many), repeats)
    return {"envs": n_envs, "physics_steps": int(ctrl.shape[0]),
            "physics_steps_per_s": n_envs * int(ctrl.shape[0]) / best, "compile_s": compile_s}


def backend_row(model, rec: Recording, impl: str, n_envs: int, steps: int, repeats: int) -> dict:
    row = {"impl": impl}
    try:
        mx, data = put(model, impl)
        row.update(speed(rec, mx, data, n_envs, steps, repeats))
        row.update(accuracy(model, rec, mx, data))
    except (RuntimeError, ValueError, NotImplementedError, FloatingPointError, ImportError) as err:
        return {**row, "failed": f"{type(err).__name__}: {err}"}
    return row


def backend_section(impls: list[str], n_envs: int, steps: int, repeats: int) -> list[dict]:
    model = scene.load_model()
    rec = record_jump(model)
    rows = []
    for impl in impls:
        rows.append(backend_row(model, rec, impl, n_envs, steps, repeats))
        r = rows[-1]
        print(f"  backend {impl:<6} " + (f"failed: {r['failed']}" if "failed" in r else
              f"{r['physics_steps_per_s']:>12,.0f} physics steps/s, jump "
              f"{r['distance_change_cm']:+.3f} cm vs CPU, loop {r['max_loop_residual_mm']:.3f} mm"),
              flush=True)
    first = rows[0]
    for r in rows:
        ok = "failed" not in r and "failed" not in first
        r["speed_vs_first"] = r["physics_steps_per_s"] / first["physics_steps_per_s"] if ok else None
    return rows
