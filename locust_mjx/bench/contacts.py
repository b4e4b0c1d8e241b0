"""How many of the scene's candidate contacts MJX's JAX back end solves (EnvConfig.max_contacts),
side by side: the env's speed and state size, and what each cap costs in accuracy.

MJX computes every candidate contact (each robot geom against the floor and the obstacle) at
every physics step and hands all of them to the constraint solver, touching or not; a cap keeps
the deepest few. Speed: the training env at one batch (:func:`env_rates.mjx_row`, random
actions). Accuracy: the scripted jump recorded in CPU MuJoCo, replayed open loop in MJX under
each cap, its torso at the CPU's touch-down against the first cap's (:mod:`backend`'s replay).
A cap below the contacts that touch at once changes the motion; one above them does not.
Where training starts: the env with every candidate contact, the presets' randomised physics and
uniform random actions in [-1, 1] (what a run's prefill steps, and an untrained policy's
flailing), its touching contacts counted after each control step: how often each cap is below
them. A cap whose physics diverges is a row that says so.
"""

from __future__ import annotations

import jax
import numpy as np
from mujoco import mjx

from locust_mjx.bench.backend import Recording, accuracy, put, record_jump
from locust_mjx.bench.config import parse_cap
from locust_mjx.bench.env_rates import mjx_row
from locust_mjx.env import scene
from locust_mjx.env.config import TRAIN_PHYSICS, EnvConfig
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.wrappers import wrap_for_training


def cap_row(cap: int | None, rec: Recording, n_envs: int, steps: int, repeats: int) -> dict:
    env = LocustEnv(EnvConfig(max_contacts=cap))
    one = mjx.make_data(env.mjx_model)
    row = {"max_contacts": "none" if cap is None else cap, "contacts": int(one._impl.ncon),  # noqa: SLF001
           "constraint_rows": int(one._impl.nefc)}  # noqa: SLF001
    try:
        row.update(mjx_row(env, n_envs, steps, repeats))
        return {**row, **accuracy(env.mj_model, rec, *put(env.mj_model, "jax"))}
    except FloatingPointError as err:
        return {**row, "failed": str(err)}


def touching_counts(n_envs: int, steps: int) -> np.ndarray:
    """(steps, n_envs) touching contacts (distance < 0) after each control step of random
    actions, every candidate contact computed, the presets' physics randomised."""
    env = LocustEnv(EnvConfig(physics=TRAIN_PHYSICS, max_contacts=None))
    wrapped = wrap_for_training(env, episode_length=env.cfg.episode_steps())
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), n_envs))

    def body(carry, key):
        action = jax.random.uniform(key, (n_envs, env.action_size), minval=-1, maxval=1)
        carry = wrapped.step(carry, action)
        return carry, (carry.data._impl.contact.dist < 0).sum(-1)  # noqa: SLF001

    keys = jax.random.split(jax.random.PRNGKey(1), steps)
    return np.asarray(jax.jit(lambda s: jax.lax.scan(body, s, keys)[1])(state))


def touching_row(caps: list[int | None], n_envs: int, steps: int) -> dict:
    counts = touching_counts(n_envs, steps).ravel()
    return {"envs": n_envs, "control_steps": steps, "max": int(counts.max()),
            "p999": float(np.percentile(counts, 99.9)),
            "share_above": {str(c): float((counts > c).mean()) for c in caps if c is not None},
            "histogram": np.bincount(counts).tolist()}


def relative_to_first(rows: list[dict]) -> None:
    """Speed ratio and jump changes of every row against the first (None where either failed)."""
    first = rows[0]
    for r in rows:
        ok = "failed" not in r and "failed" not in first
        r["speed_vs_first"] = r["env_steps_per_s"] / first["env_steps_per_s"] if ok else None
        for key in ("distance", "height", "apex"):
            r[f"{key}_vs_first_cm"] = (r[f"{key}_change_cm"] - first[f"{key}_change_cm"]
                                       if ok else None)


def contacts_section(caps: list[str], n_envs: int, steps: int, repeats: int,
                     touch_steps: int) -> dict:
    parsed = [parse_cap(c) for c in caps]  # every cap is checked before any runs
    rec = record_jump(scene.load_model())  # CPU MuJoCo: the same recording for every cap
    rows = []
    for cap in parsed:
        rows.append(cap_row(cap, rec, n_envs, steps, repeats))
        r = rows[-1]
        print(f"  contacts {r['max_contacts']!s:<5} {r['constraint_rows']:>4} rows " + (
            f"failed: {r['failed']}" if "failed" in r else
            f"{r['env_steps_per_s']:>12,.0f} env steps/s, scripted jump "
            f"{r['distance_change_cm']:+.3f} cm vs CPU MuJoCo"), flush=True)
    relative_to_first(rows)
    touching = touching_row(parsed, n_envs, touch_steps)
    print(f"  contacts touching under random actions: at most {touching['max']}, "
          f"99.9th percentile {touching['p999']:.0f}", flush=True)
    return {"caps": rows, "touching": touching}
