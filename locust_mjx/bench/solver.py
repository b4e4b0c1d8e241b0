"""Solver settings side by side: MJX env speed at one batch, and what each costs in accuracy.

A variant is ``key=value[,key=value...]`` over ``MjModel.opt`` (``iterations``,
``ls_iterations``, ``solver`` = newton / cg, ``timestep``, ``jacobian`` = dense / sparse, or any
other numeric option), applied to the scene model before MJX gets it; ``baseline`` is the shipped
XML. Speed: the env steps/s of :func:`env_rates.mjx_row` (a longer ``timestep`` means fewer
physics steps per control step). Accuracy: the scripted jump (:mod:`scripted`) in CPU MuJoCo with
the same options, against the first variant's: the change in jump distance and apex, and the largest
loop-closure residual of the six-bar linkages.
"""

from __future__ import annotations

import mujoco
from mujoco import mjx

from locust_mjx.bench.env_rates import mjx_row
from locust_mjx.env import scene
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.locust_env import LocustEnv, substeps
from locust_mjx.robot.scripted import run_scripted_jump

ENUMS = {"solver": ("mjtSolver", "mjSOL_"), "jacobian": ("mjtJacobian", "mjJAC_"),
         "cone": ("mjtCone", "mjCONE_"), "integrator": ("mjtIntegrator", "mjINT_")}


def parse_variant(text: str) -> dict:
    """``"iterations=2,solver=cg"`` -> {"iterations": 2, "solver": mjSOL_CG}; errors name the part."""
    if text == "baseline":
        return {}
    out = {}
    for part in text.split(","):
        key, sep, value = part.partition("=")
        if not sep or not hasattr(mujoco.MjOption(), key):
            raise ValueError(f"solver variant {text!r}: {part!r} is not OPTION=VALUE with an "
                             "MjModel.opt field")
        if key in ENUMS:
            enum, prefix = ENUMS[key]
            member = getattr(getattr(mujoco, enum), prefix + value.upper(), None)
            if member is None:
                raise ValueError(f"solver variant {text!r}: {value!r} is not a {enum}")
            out[key] = int(member)
        else:
            out[key] = float(value) if "." in value or "e" in value else int(value)
    return out


def apply_variant(model: mujoco.MjModel, options: dict) -> mujoco.MjModel:
    for key, value in options.items():
        setattr(model.opt, key, value)
    return model


def variant_env(options: dict) -> LocustEnv:
    env = LocustEnv(EnvConfig())
    apply_variant(env.mj_model, options)
    env.mjx_model = mjx.put_model(env.mj_model)
    env.n_substeps = substeps(env.cfg, env.mj_model)
    return env


def scripted_accuracy(options: dict) -> dict:
    model = apply_variant(scene.load_model(), options)
    return run_scripted_jump(model, mujoco.MjData(model))


def variant_row(name: str, options: dict, n_envs: int, steps: int, repeats: int) -> dict:
    """One variant's speed and scripted jump; a variant whose physics diverges (or whose
    scripted jump never lands) is kept as a row that says so, since that is the answer for it."""
    row = {"variant": name}
    try:
        row.update(mjx_row(variant_env(options), n_envs, steps, repeats))
        jump = scripted_accuracy(options)
    except (FloatingPointError, RuntimeError) as err:
        return {**row, "failed": str(err)}
    return {**row, "jump_distance_m": jump["distance"], "apex_m": jump["apex"],
            "max_loop_residual_mm": 1000 * jump["max_loop_residual"]}


def relative_to_first(rows: list[dict]) -> None:
    """Speed ratio and jump changes of every row against the first (None where either failed)."""
    first = rows[0]
    for r in rows:
        ok = "failed" not in r and "failed" not in first
        r["speed_vs_first"] = r["env_steps_per_s"] / first["env_steps_per_s"] if ok else None
        r["distance_change_cm"] = (100 * (r["jump_distance_m"] - first["jump_distance_m"])
                                   if ok else None)
        r["apex_change_cm"] = 100 * (r["apex_m"] - first["apex_m"]) if ok else None


def solver_section(variants: list[str], n_envs: int, steps: int, repeats: int) -> list[dict]:
    parsed = {v: parse_variant(v) for v in variants}  # every variant is checked before any runs
    rows = []
    for name, options in parsed.items():
        rows.append(variant_row(name, options, n_envs, steps, repeats))
        r = rows[-1]
        print(f"  solver {name:<28} " + (f"failed: {r['failed']}" if "failed" in r else
              f"{r['env_steps_per_s']:>12,.0f} env steps/s, jump {r['jump_distance_m']:.4f} m, "
              f"loop {r['max_loop_residual_mm']:.3f} mm"), flush=True)
    relative_to_first(rows)
    return rows
