"""Ratios between sections of one run, the printed table, and the JSON file."""

from __future__ import annotations

import json
import math
from pathlib import Path


def _get(result: dict, *path):
    for key in path:
        if not isinstance(result, dict) or key not in result:
            return None
        result = result[key]
    return result


def _ratio(num, den):
    return None if num is None or not den else num / den


def ratios(result: dict) -> dict:
    best = max(result.get("mjx", []), key=lambda r: r["physics_steps_per_s"], default=None)
    mjx_phys = None if best is None else best["physics_steps_per_s"]
    mjx_env = None if best is None else best["env_steps_per_s"]
    ours = _get(result, "sac", "env_steps_per_s")
    return {
        "mjx_best_envs": None if best is None else best["envs"],
        "mjx_vs_cpu_all_cores": _ratio(mjx_phys, _get(result, "cpu", "rollout_all_cores",
                                                      "physics_steps_per_s")),
        "mjx_vs_cpu_one_thread": _ratio(mjx_phys, _get(result, "cpu", "rollout_one_thread",
                                                       "physics_steps_per_s")),
        "mjx_env_vs_cpu_twin": _ratio(mjx_env, _get(result, "cpu", "twin", "env_steps_per_s")),
        "cpu_all_cores_vs_one_thread": _ratio(
            _get(result, "cpu", "rollout_all_cores", "physics_steps_per_s"),
            _get(result, "cpu", "rollout_one_thread", "physics_steps_per_s")),
        "sac_vs_brax_sac": _ratio(ours, _get(result, "brax_sac", "env_steps_per_s")),
        "sac_vs_sb3_sac": _ratio(ours, _get(result, "sb3_sac", "env_steps_per_s")),
        "host_train_vs_mjx": _host_vs_mjx(result),
    }


def _host_vs_mjx(result: dict):
    """CPU MuJoCo's training env steps/s over MJX's, at the most cores both ran at."""
    rows = [r for r in result.get("host_train", []) if r.get("train_speed_vs_mjx") is not None]
    return max(rows, key=lambda r: r["cores"])["train_speed_vs_mjx"] if rows else None


def compile_summary(result: dict) -> dict:
    """(e): reset and step at the largest MJX batch, and the training epoch."""
    last = result["mjx"][-1] if result.get("mjx") else {}
    return {"envs": last.get("envs"), "reset_s": last.get("reset_compile_s"),
            "step_s": last.get("step_compile_s"), "sac_epoch_s": _get(result, "sac", "epoch_compile_s"),
            "sac_init_s": _get(result, "sac", "init_compile_s"),
            "sac_prefill_s": _get(result, "sac", "prefill_compile_s")}


def _fmt(x, spec=",.0f") -> str:
    return "-" if x is None else format(x, spec)


def print_mjx(result: dict) -> None:
    if not result.get("mjx"):
        return
    cpu_all = _get(result, "cpu", "rollout_all_cores", "physics_steps_per_s")
    print(f"{'MJX envs':>9} {'env steps/s':>12} {'physics/s':>13} {'x CPU all':>9} "
          f"{'reset c.s':>9} {'step c.s':>9} {'B/env':>9}")
    for r in result["mjx"]:
        print(f"{r['envs']:>9} {r['env_steps_per_s']:>12,.0f} {r['physics_steps_per_s']:>13,.0f} "
              f"{_fmt(_ratio(r['physics_steps_per_s'], cpu_all), '.2f'):>9} "
              f"{r['reset_compile_s']:>9.1f} {r['step_compile_s']:>9.1f} "
              f"{_fmt(r['state_bytes_per_env_measured']):>9}")


def _print_variants(rows: list[dict], key: str, title: str, width: int, columns: str,
                    line) -> None:
    """A section's table of variants: a header, then per row its name (``key``) and either
    ``line(row)`` or the reason it failed."""
    print(f"{title:<{width}} {columns}")
    for r in rows:
        rest = f"failed: {r['failed']}" if "failed" in r else line(r)
        print(f"{r[key]:<{width}} {rest}")


def print_solver(result: dict) -> None:
    if not result.get("solver"):
        return
    _print_variants(
        result["solver"], "variant", "solver variant", 30,
        f"{'env steps/s':>12} {'x first':>8} {'jump cm':>8} {'apex cm':>8} {'loop mm':>8}",
        lambda r: (f"{r['env_steps_per_s']:>12,.0f} {_fmt(r['speed_vs_first'], '.2f'):>8} "
                   f"{_fmt(r['distance_change_cm'], '+.2f'):>8} "
                   f"{_fmt(r['apex_change_cm'], '+.2f'):>8} {r['max_loop_residual_mm']:>8.3f}"))


def print_contacts(result: dict) -> None:
    if not result.get("contacts"):
        return
    touching = result["contacts"]["touching"]
    _print_variants(
        result["contacts"]["caps"], "max_contacts", "max contacts", 12,
        f"{'rows':>5} {'env steps/s':>12} {'x first':>8} {'B/env':>9} {'jump cm':>8} "
        f"{'height cm':>9} {'apex cm':>8}",
        lambda r: (f"{r['constraint_rows']:>5} {r['env_steps_per_s']:>12,.0f} "
                   f"{r['speed_vs_first']:>8.2f} {_fmt(r['state_bytes_per_env_measured']):>9} "
                   f"{r['distance_vs_first_cm']:>+8.3f} {r['height_vs_first_cm']:>+9.3f} "
                   f"{r['apex_vs_first_cm']:>+8.3f}"))
    above = ", ".join(f"{100 * v:.3f}% above {c}" for c, v in touching["share_above"].items())
    print(f"touching under random actions ({touching['envs']} envs x {touching['control_steps']} "
          f"steps): at most {touching['max']}" + (f"; {above}" if above else ""))


def print_backend(result: dict) -> None:
    if not result.get("backend"):
        return
    _print_variants(
        result["backend"], "impl", "MJX impl", 8,
        f"{'envs':>6} {'physics/s':>13} {'x first':>8} {'compile s':>9} {'jump cm':>8} "
        f"{'apex cm':>8} {'loop mm':>8}",
        lambda r: (f"{r['envs']:>6} {r['physics_steps_per_s']:>13,.0f} "
                   f"{_fmt(r['speed_vs_first'], '.2f'):>8} {r['compile_s']:>9.1f} "
                   f"{r['distance_change_cm']:>+8.3f} {r['apex_change_cm']:>+8.3f} "
                   f"{r['max_loop_residual_mm']:>8.3f}"))


def print_backend_train(result: dict) -> None:
    if not result.get("backend_train"):
        return
    _print_variants(
        result["backend_train"], "impl", "MJX impl", 8,
        f"{'envs':>6} {'env steps/s':>12} {'x first':>8} {'train steps/s':>13} {'x first':>8} "
        f"{'grad/s':>8} {'step c.s':>8} {'epoch c.s':>9}",
        lambda r: (f"{r['envs']:>6} {r['env_steps_per_s']:>12,.0f} "
                   f"{_fmt(r['env_speed_vs_first'], '.2f'):>8} {r['train_env_steps_per_s']:>13,.0f} "
                   f"{_fmt(r['train_speed_vs_first'], '.2f'):>8} {r['grad_steps_per_s']:>8,.1f} "
                   f"{r['step_compile_s']:>8.1f} {r['epoch_compile_s']:>9.1f}"))


def print_host_train(result: dict) -> None:
    if not result.get("host_train"):
        return
    rows = [dict(r, name=f"{r['impl']}, {r['cores']} cores") for r in result["host_train"]]
    _print_variants(
        rows, "name", "training back end", 20,
        f"{'envs':>6} {'env steps/s':>12} {'grad steps/s':>12} {'x MJX':>7} {'collection/s':>12}",
        lambda r: (f"{r['envs']:>6} {r['env_steps_per_s']:>12,.0f} {r['grad_steps_per_s']:>12,.1f} "
                   f"{_fmt(r.get('train_speed_vs_mjx'), '.2f'):>7} "
                   f"{_fmt(r.get('collect_env_steps_per_s')):>12}"))


def print_sac_variants(result: dict, section: str = "sac_variants",
                       title: str = "SAC variant") -> None:
    if not result.get(section):
        return
    _print_variants(
        result[section], "variant", title, 30,
        f"{'env steps/s':>12} {'grad steps/s':>12} {'x first':>8} {'epoch c.s':>9}",
        lambda r: (f"{r['env_steps_per_s']:>12,.0f} {r['grad_steps_per_s']:>12,.1f} "
                   + (f"{r['speed_vs_first']:>8.2f}" if "speed_vs_first" in r else f"{'-':>8}")
                   + f" {r['epoch_compile_s']:>9.1f}"))


def print_randomisation(result: dict) -> None:
    if not result.get("randomisation"):
        return
    print(f"{'randomised physics, envs':>24} {'randomised/s':>13} {'fixed/s':>13} {'ratio':>6}")
    for r in result["randomisation"]:
        print(f"{r['envs']:>24} {r['randomised_env_steps_per_s']:>13,.0f} "
              f"{r['fixed_env_steps_per_s']:>13,.0f} {r['randomised_vs_fixed']:>6.2f}")


def print_rates(result: dict) -> None:
    rows = [("CPU MuJoCo rollout, 1 thread", _get(result, "cpu", "rollout_one_thread")),
            (f"CPU MuJoCo rollout, {_get(result, 'cpu', 'rollout_all_cores', 'threads')} threads",
             _get(result, "cpu", "rollout_all_cores")),
            ("CPU twin env (Python), 1 thread", _get(result, "cpu", "twin")),
            ("our SAC (training)", result.get("sac")), ("brax SAC (training)", result.get("brax_sac")),
            ("SB3 SAC (training, 1 env)", result.get("sb3_sac"))]
    rows = [(name, row) for name, row in rows if row is not None]
    if not rows:
        return
    print(f"{'':<36} {'env steps/s':>12} {'physics/s':>13} {'grad steps/s':>12}")
    for name, row in rows:
        if "skipped" in row:
            print(f"{name:<36} skipped: {row['skipped']}")
            continue
        print(f"{name:<36} {_fmt(row.get('env_steps_per_s')):>12} "
              f"{_fmt(row.get('physics_steps_per_s')):>13} {_fmt(row.get('grad_steps_per_s')):>12}")


def print_report(result: dict) -> None:
    m = result["machine"]
    print(f"\ndevice {m['device']}, CPU {m['cpu']}, jax {m['jax']}, mujoco {m['mujoco']}")
    print_mjx(result)
    print_solver(result)
    print_contacts(result)
    print_backend(result)
    print_backend_train(result)
    print_host_train(result)
    print_randomisation(result)
    print_sac_variants(result)
    print_sac_variants(result, "xla_flags", "SAC under XLA flags")
    print_rates(result)
    # a run of a few sections leaves most summary numbers unmeasured: print only the measured
    c = {k: v for k, v in result.get("compile", {}).items() if k != "envs" and v is not None}
    if c:
        envs = result["compile"]["envs"]
        print("compile s: " + ", ".join(f"{k} {_fmt(v, '.1f')}" for k, v in c.items())
              + (f" (reset/step at {envs} envs)" if envs is not None else ""))
    if "memory" in result:
        print("memory B: " + ", ".join(f"{k} {_fmt(v)}" for k, v in result["memory"].items()))
    ratios = {k: v for k, v in result.get("ratios", {}).items() if v is not None}
    if ratios:
        print("ratios: " + ", ".join(f"{k} {_fmt(v, '.3g')}" for k, v in ratios.items()))


def finite_or_none(tree):
    """JSON has no NaN or infinity: they become null."""
    if isinstance(tree, dict):
        return {k: finite_or_none(v) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [finite_or_none(v) for v in tree]
    if isinstance(tree, float) and not math.isfinite(tree):
        return None
    return tree


def write_json(result: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(finite_or_none(result), indent=2, default=str))
