"""Which part of the initial-state noise a policy's landing scatter comes from, in CPU MuJoCo.

Runs eval.py's episodes once with the noise the policy was trained with, once with none, and once
with each noise component alone (the others set to 0), and prints, per task and setting, the
mean landing error, the spread of the miss along x and across, and the landings over 3 cm (the
per-landing bound of the accuracy target; also counted per setting over all tasks). A component
whose row alone reaches the full setting's spread is what the scatter comes from; the noiseless
row is the policy's bias, which no spread hides. The tilt's row (and the full one) also start 2 mm higher:
the reset lifts the robot by what the largest tilt could push into the ground. ``--hold-steps``
evaluates every setting with that hold (EnvConfig.hold_steps) instead of the policy's own.
``--tilt-fit`` adds, per task, how much of the tilt-alone row's sideways miss a linear and a
quadratic least-squares fit in the start's roll and pitch explain (R^2).

    python tools/noise_ablation.py results/gpu_all_150m/policy --types over down up \\
        --distances 0.5 0.7 --seeds 12
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import numpy as np

from locust_mjx.core.runtime import configure_cpu_runtime
from locust_mjx.env import features as F
from locust_mjx.env.config import InitNoise
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import evaluation
from locust_mjx.learn.policy import Policy


def settings(noise: InitNoise) -> dict[str, InitNoise]:
    """'all' (as given), 'none', then each component alone, in InitNoise's field order."""
    names = [f.name for f in dataclasses.fields(noise)]
    none = dataclasses.replace(noise, **dict.fromkeys(names, 0.0))
    alone = {name: dataclasses.replace(none, **{name: getattr(noise, name)}) for name in names
             if getattr(noise, name) != 0.0}
    return {"all": noise, "none": none, **alone}


def base_config(policy, hold_steps: int | None):
    """The policy's env config, with ``hold_steps`` in place of its own where given."""
    base = evaluation.env_config_of(policy)
    return base if hold_steps is None else dataclasses.replace(base, hold_steps=hold_steps)


def ablation(policy, tasks: list[FixedTask], seeds: int, first_seed: int = 0,
             hold_steps: int | None = None) -> list[dict]:
    """One summary row per (setting, task), with the setting's name under 'noise';
    ``hold_steps`` replaces the policy's own (EnvConfig.hold_steps) in every setting."""
    base = base_config(policy, hold_steps)
    rows = []
    for label, noise in settings(base.noise).items():
        count = 1 if label == "none" else seeds  # no noise: every seed gives the same episode
        eps = evaluation.run_grid(policy, tasks, count, dataclasses.replace(base, noise=noise),
                                  first_seed=first_seed)
        by_task: dict[FixedTask, list] = {}
        for ep in eps:
            by_task.setdefault(ep.task, []).append(ep)
        for task in sorted(by_task, key=dataclasses.astuple):  # summarize's order
            row, = evaluation.summarize(by_task[task])
            rows.append({"noise": label, **row,
                         "missed": evaluation.landings_over(by_task[task])["missed"]})
    return rows


def totals(rows: list[dict]) -> list[dict]:
    """Per setting, in the rows' order: the landings over 3 cm (or flipped, or diverged) among
    all of its episodes, with the rate's Wilson interval: the measure a grid's rows at the
    target hang on (docs/results.md)."""
    out: dict[str, dict] = {}
    for r in rows:
        t = out.setdefault(r["noise"], {"noise": r["noise"], "missed": 0, "episodes": 0})
        t["missed"] += r["missed"]
        t["episodes"] += r["episodes"]
    for t in out.values():
        t["rate_low"], t["rate_high"] = evaluation.wilson_interval(t["missed"], t["episodes"])
    return list(out.values())


def r_squared(x: np.ndarray, y: np.ndarray) -> float:
    """The share of y's variance that a least-squares fit on the columns of x explains."""
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return float(1.0 - np.var(y - x @ coef) / np.var(y))


def tilt_fit(policy, tasks: list[FixedTask], seeds: int, first_seed: int = 0,
             hold_steps: int | None = None) -> list[dict]:
    """Per task, over the tilt-alone starts: R^2 of the sideways miss fitted linearly in the
    start's (roll, pitch), and with their squares and product added."""
    base = base_config(policy, hold_steps)
    if base.noise.tilt == 0.0:
        raise ValueError("the policy's env config has no tilt noise to fit")
    cfg = dataclasses.replace(base, noise=settings(base.noise)["tilt"])
    twin = CpuLocustEnv(cfg)
    rows = []
    for task in tasks:
        eps = evaluation.run_grid(policy, [task], seeds, cfg, first_seed=first_seed)
        tilt = []
        for ep in eps:  # the same reset again, to read the start's attitude
            twin.reset(jax.random.PRNGKey(ep.seed), task.to_task())
            tilt.append(F.roll_pitch_yaw(twin.data.qpos[3:7], np)[:2])
        roll, pitch = np.array(tilt).T
        across = np.array([100 * (e.metrics.landing_y - e.metrics.target_y) for e in eps])
        linear = np.column_stack([np.ones_like(roll), roll, pitch])
        quadratic = np.column_stack([linear, roll**2, pitch**2, roll * pitch])
        rows.append({"type": task.kind, "distance_m": task.distance, "starts": len(eps),
                     "across_sd_cm": float(across.std()),
                     "r2_linear": r_squared(linear, across),
                     "r2_quadratic": r_squared(quadratic, across)})
    return rows


def markdown(rows: list[dict]) -> str:
    out = ["| type | distance | noise | mean error | max error | along x: mean | along x: sd "
           "| across: mean | across: sd | over 3 cm |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["type"], r["distance_m"])):
        out.append(f"| {r['type']} | {100 * r['distance_m']:.0f} cm | {r['noise']} "
                   f"| {r['mean_error_cm']:.2f} cm | {r['max_error_cm']:.2f} cm "
                   f"| {r['mean_overshoot_cm']:+.2f} cm | {r['along_sd_cm']:.2f} cm "
                   f"| {r['lateral_mean_cm']:+.2f} cm | {r['lateral_sd_cm']:.2f} cm "
                   f"| {r['missed']} / {r['episodes']} |")
    out += ["", "| noise | landings over 3 cm | rate (95% Wilson) |", "|---|---|---|"]
    for t in totals(rows):
        out.append(f"| {t['noise']} | {t['missed']} / {t['episodes']} | "
                   f"{100 * t['missed'] / t['episodes']:.1f}% ({100 * t['rate_low']:.1f}-"
                   f"{100 * t['rate_high']:.1f}%) |")
    return "\n".join(out)


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("policy", type=Path)
    top.add_argument("--types", nargs="+", default=["over", "down", "up"])
    top.add_argument("--distances", nargs="+", type=float, default=[0.5, 0.7])
    top.add_argument("--seeds", type=int, default=12, help="noisy starts per task and setting")
    top.add_argument("--first-seed", type=int, default=0)
    top.add_argument("--hold-steps", type=int, default=None,
                     help="evaluate with this hold (EnvConfig.hold_steps) instead of the policy's")
    top.add_argument("--tilt-fit", action="store_true",
                     help="also fit the tilt-alone row's sideways miss in the start's roll, pitch")
    top.add_argument("--json", type=Path, default=None, help="also write the rows here (new file)")
    args = top.parse_args()
    if args.seeds < 2:
        top.error("--seeds must be at least 2 (a spread needs two starts)")
    if args.first_seed < 0:
        top.error(f"--first-seed {args.first_seed}: seeds start at 0")
    if args.tilt_fit and args.seeds < 7:
        top.error("--tilt-fit needs --seeds of at least 7 (the quadratic fit has 6 terms)")
    if args.json is not None and args.json.exists():
        top.error(f"{args.json} exists: not overwriting it")
    configure_cpu_runtime()
    tasks = evaluation.grid_tasks(args.types, args.distances)
    policy = Policy(args.policy)
    rows = ablation(policy, tasks, args.seeds, args.first_seed, args.hold_steps)
    print(markdown(rows))
    fits = []
    if args.tilt_fit:
        fits = tilt_fit(policy, tasks, args.seeds, args.first_seed, args.hold_steps)
        print("\n| type | distance | tilt-alone starts | across sd | R^2 linear | R^2 quadratic |")
        print("|---|---|---|---|---|---|")
        for f in fits:
            print(f"| {f['type']} | {100 * f['distance_m']:.0f} cm | {f['starts']} "
                  f"| {f['across_sd_cm']:.2f} cm | {f['r2_linear']:.2f} | {f['r2_quadratic']:.2f} |")
    if args.json is not None:
        args.json.write_text(json.dumps({"policy": str(args.policy), "seeds": args.seeds,
                                         "first_seed": args.first_seed,
                                         "hold_steps": args.hold_steps, "rows": rows,
                                         "totals": totals(rows),
                                         "tilt_fit": fits}, indent=1))


if __name__ == "__main__":
    main()
