"""How the noisy start comes down onto its feet under the hold PD, in CPU MuJoCo.

For each task and seed it resets the CPU twin with the noise of the policy's env config (or the
default EnvConfig's), measures how far the lowest foot starts above what it stands on, then lets
the hold PD (EnvConfig.hold_steps, toward the home crouch) drive the joints for ``--steps``
control steps and records, per step, how many of the six feet touch the world and the torso's
speed. A start has settled at the first step from which all six feet stay down and the torso
stays under ``--speed`` m/s up to the last step; that is how long a hold needs to be.

    python tools/start_settle.py --policy results/gpu_all_150m/policy --types over down up \\
        --distances 0.7 --seeds 12 --steps 40
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import mujoco
import numpy as np

from locust_mjx import constants as C
from locust_mjx.core.runtime import configure_cpu_runtime
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import evaluation
from locust_mjx.learn.policy import Policy

REACH_M = 0.05  # clearances are measured up to this far


@dataclasses.dataclass(frozen=True)
class Start:
    """One noisy start under the hold."""

    task: FixedTask
    seed: int
    clearance_m: float
    """the lowest foot's height above the nearest world geom at the reset (negative: inside it)"""
    feet_down: list[int]
    """per control step, how many of the six feet touch the world"""
    speed: list[float]
    """per control step, the torso's linear speed (m/s)"""


def _world_geoms(model) -> list[int]:
    """Every geom that can collide and is not the robot's (the floor, the obstacle)."""
    robot = model.body(C.TORSO).rootid[0]
    return [g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] != robot
            and (model.geom_contype[g] or model.geom_conaffinity[g])]


def lowest_clearance(model, data, feet: list[int], world: list[int]) -> float:
    """The smallest distance from a foot geom to a world geom (floor or obstacle)."""
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(model, data, f, w, REACH_M, fromto)
               for f in feet for w in world)


def count_feet_down(model, data, feet: set[int], world: set[int]) -> int:
    down = set()
    for c in data.contact[:data.ncon]:
        pair = {int(c.geom[0]), int(c.geom[1])}
        if pair & world and c.dist <= 0.0:
            down |= pair & feet
    return len(down)


def run_start(twin: CpuLocustEnv, task: FixedTask, seed: int) -> Start:
    model, data = twin.model, twin.data
    feet = [model.geom(name).id for name in C.FOOT_GEOMS]
    world = _world_geoms(model)
    twin.reset(jax.random.PRNGKey(seed), task.to_task())
    clearance = lowest_clearance(model, data, feet, world)
    feet_set, world_set = set(feet), set(world)
    down, speed = [], []
    for _ in range(twin.cfg.hold_steps):
        twin.step(np.zeros(model.nu))  # the hold PD replaces the action
        down.append(count_feet_down(model, data, feet_set, world_set))
        speed.append(float(np.linalg.norm(data.qvel[:3])))
    return Start(task, seed, clearance, down, speed)


def settle_step(start: Start, speed: float) -> int | None:
    """The first control step (1-based) from which all six feet stay down and the torso stays
    under ``speed`` m/s; None if the hold ends first."""
    calm = [d == len(C.FOOT_GEOMS) and v < speed
            for d, v in zip(start.feet_down, start.speed, strict=True)]
    if not calm[-1]:
        return None
    last_unsettled = max((i for i, ok in enumerate(calm) if not ok), default=-1)
    return last_unsettled + 2


def summarize(starts: list[Start], speed: float, at: int) -> list[dict]:
    """Per task: the lowest foot's start clearance (mean, max); at control step ``at``, the
    fewest feet down and the fastest torso; and the settling step (median, max; None where a
    start had not settled by the end of the hold)."""
    rows = []
    for task in dict.fromkeys(s.task for s in starts):
        group = [s for s in starts if s.task == task]
        settled = [settle_step(s, speed) for s in group]
        done = [s for s in settled if s is not None]
        rows.append({"type": task.kind, "distance_m": task.distance, "starts": len(group),
                     "clearance_mean_mm": 1e3 * float(np.mean([s.clearance_m for s in group])),
                     "clearance_max_mm": 1e3 * max(s.clearance_m for s in group),
                     "at_step": at,
                     "fewest_feet_down": min(s.feet_down[at - 1] for s in group),
                     "fastest_cm_s": 100 * max(s.speed[at - 1] for s in group),
                     "settle_median": float(np.median(done)) if len(done) == len(group) else None,
                     "settle_max": max(done) if len(done) == len(group) else None,
                     "unsettled": len(group) - len(done)})
    return rows


def markdown(rows: list[dict], speed: float) -> str:
    out = ["| type | distance | starts | lowest foot at reset: mean, max | at step | fewest feet "
           f"down | fastest torso | settled (all 6 down, < {100 * speed:g} cm/s): median, max |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        settled = (f"{r['settle_median']:g}, {r['settle_max']}" if r["unsettled"] == 0
                   else f"{r['unsettled']} of {r['starts']} not by the end")
        out.append(f"| {r['type']} | {100 * r['distance_m']:.0f} cm | {r['starts']} "
                   f"| {r['clearance_mean_mm']:.2f}, {r['clearance_max_mm']:.2f} mm "
                   f"| {r['at_step']} | {r['fewest_feet_down']} | {r['fastest_cm_s']:.2f} cm/s "
                   f"| {settled} |")
    return "\n".join(out)


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("--policy", type=Path, default=None,
                     help="take the noise from this policy's env config (default: EnvConfig's)")
    top.add_argument("--types", nargs="+", default=["over", "down", "up"])
    top.add_argument("--distances", nargs="+", type=float, default=[0.7])
    top.add_argument("--seeds", type=int, default=12)
    top.add_argument("--first-seed", type=int, default=0)
    top.add_argument("--steps", type=int, default=40, help="control steps of hold")
    top.add_argument("--speed", type=float, default=0.009, help="m/s: at rest below this")
    top.add_argument("--at", type=int, default=10, help="also report the feet and speed here")
    top.add_argument("--json", type=Path, default=None, help="also write the rows here (new file)")
    args = top.parse_args()
    if args.seeds < 1 or args.first_seed < 0:
        top.error("--seeds must be at least 1 and --first-seed at least 0")
    if not 1 <= args.at <= args.steps:
        top.error(f"--at {args.at} must be a step of the hold (1 to --steps {args.steps})")
    if args.json is not None and args.json.exists():
        top.error(f"{args.json} exists: not overwriting it")
    configure_cpu_runtime()
    base = evaluation.env_config_of(Policy(args.policy)) if args.policy else EnvConfig()
    twin = CpuLocustEnv(dataclasses.replace(base, hold_steps=args.steps))
    tasks = evaluation.grid_tasks(args.types, args.distances)
    starts = [run_start(twin, task, seed) for task in tasks
              for seed in range(args.first_seed, args.first_seed + args.seeds)]
    rows = summarize(starts, args.speed, args.at)
    print(markdown(rows, args.speed))
    if args.json is not None:
        args.json.write_text(json.dumps({"policy": str(args.policy), "args": {
            k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
