"""How many of the scene's candidate contacts MJX's JAX back end solves (EnvConfig.max_contacts),
side by side: the env's speed and state size, and what each cap costs in accuracy.

MJX computes every candidate contact (each robot geom against the floor and the obstacle) at
every physics step and hands all of them to the constraint solver, touching or not; a cap keeps
the deepest few. Speed: the training env at one batch (:func:`env_rates.mjx_row`, random
actions). Accuracy: the scripted jump recorded in CPU MuJoCo, replayed open loop in MJX under
each cap, its torso at the CPU's touch-down against the first cap's (:mod:`backend`'s replay).
A cap below the contacts that touch at once changes the motion; one above them does not.
"""

from __future__ import annotations

from mujoco import mjx

from locust_mjx.bench.backend import accuracy, put, record_jump
from locust_mjx.bench.config import parse_cap
from locust_mjx.bench.env_rates import mjx_row
from locust_mjx.env import scene
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.locust_env import LocustEnv


def cap_row(cap: int | None, n_envs: int, steps: int, repeats: int) -> dict:
    env = LocustEnv(EnvConfig(max_contacts=cap))
    one = mjx.make_data(env.mjx_model)
    row = {"max_contacts": "none" if cap is None else cap, "contacts": int(one._impl.ncon),  # noqa: SLF001
           "constraint_rows": int(one._impl.nefc)}  # noqa: SLF001
    row.update(mjx_row(env, n_envs, steps, repeats))
    model = scene.load_model(max_contacts=cap)
    return {**row, **accuracy(model, record_jump(model), *put(model, "jax"))}


def relative_to_first(rows: list[dict]) -> None:
    first = rows[0]
    for r in rows:
        r["speed_vs_first"] = r["env_steps_per_s"] / first["env_steps_per_s"]
        for key in ("distance", "height", "apex"):
            r[f"{key}_vs_first_cm"] = r[f"{key}_change_cm"] - first[f"{key}_change_cm"]


def contacts_section(caps: list[str], n_envs: int, steps: int, repeats: int) -> list[dict]:
    parsed = [parse_cap(c) for c in caps]  # every cap is checked before any runs
    rows = []
    for cap in parsed:
        rows.append(cap_row(cap, n_envs, steps, repeats))
        r = rows[-1]
        print(f"  contacts {r['max_contacts']!s:<5} {r['constraint_rows']:>4} rows "
              f"{r['env_steps_per_s']:>12,.0f} env steps/s, scripted jump "
              f"{r['distance_change_cm']:+.3f} cm vs CPU MuJoCo", flush=True)
    relative_to_first(rows)
    return rows
