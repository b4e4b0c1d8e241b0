"""How much friction a policy's take-off needs: the ratio of tangential to normal contact force
under its feet while it pushes off, replayed in CPU MuJoCo at every physics substep.

    python -m locust_mjx.evaluate.traction POLICY [--types over down up] [--distances ...]
        [--seeds 10] [--first-seed 10000]   (python -m locust_mjx.evaluate.traction --help)

A foot slips where its contact's tangential force would have to exceed friction x its normal
force. The ratio the policy asks of the ground at nominal physics (friction 0.9) says at which
friction its push starts to slip: a take-off whose feet pull at 0.7 of their load fails on a
floor of 0.5. Per row: the peak over the take-off of the net ratio (all feet together: the
whole body sliding) and the peak of any one loaded contact (a foot sliding), and the share of
the take-off's normal impulse delivered above 0.5.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Annotated

import jax
import mujoco
import numpy as np
import tyro

from locust_mjx.constants import REPORT_SEEDS
from locust_mjx.core.cli_help import run_command
from locust_mjx.env import features as F
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.evaluate.evaluation import check_seeds, env_config_of, grid_tasks
from locust_mjx.learn.policy import Policy, PolicyError
from locust_mjx.robot.model import total_mass

LOADED = 0.05
"""a contact counts for the per-contact peak once its normal force exceeds this share of the
robot's weight (the ratio of a grazing contact is noise)"""
SLIP_AT = 0.5
"""the friction whose share of the impulse is reported (the low end of the training range)"""


@dataclasses.dataclass
class Forces:
    """Per substep of the take-off: the net normal and tangential force of the feet's ground
    contacts and the largest ratio of any loaded contact."""

    normal: list = dataclasses.field(default_factory=list)
    tangential: list = dataclasses.field(default_factory=list)
    worst_contact: list = dataclasses.field(default_factory=list)


def ground_forces(model, data, frame: F.Frame) -> tuple[float, float, list[tuple[float, float]]]:
    """(net vertical force on the feet, |net horizontal force|, per-contact (normal,
    |tangential|)) of every contact between a foot and the floor or the obstacle, N."""
    feet = set(int(g) for g in frame.foot_geoms)
    world = {frame.floor_geom, frame.obstacle_geom}
    net = np.zeros(3)
    each = []
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if not ((g1 in feet and g2 in world) or (g2 in feet and g1 in world)):
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        frame_rows = c.frame.reshape(3, 3)  # rows: the contact normal, then two tangents
        normal, tangential = float(f6[0]), float(np.hypot(f6[1], f6[2]))
        # the force is geom1's on geom2, its normal from geom1 to geom2: the foot's is + or -
        on_foot = frame_rows.T @ f6[:3] * (1.0 if g2 in feet else -1.0)
        net += on_foot
        each.append((normal, tangential))
    # the net force split along the vertical: every start surface (floor, platform top) is level
    if not each:
        return 0.0, 0.0, []
    up = np.array([0.0, 0.0, 1.0])
    n_net = float(net @ up)
    t_net = float(np.linalg.norm(net - n_net * up))
    return n_net, t_net, each


def takeoff_forces(twin: CpuLocustEnv, act, task, seed: int, weight: float) -> Forces:
    """Replay one deterministic episode and collect the take-off's forces (after the hold, until
    the stage leaves take-off)."""
    out = Forces()

    def pushing() -> bool:  # the info of the step being taken: it changes after its substeps
        return bool(twin.info["hold_left"] == 0 and twin.info["stage"] == F.TAKEOFF)

    def record(data):
        if not pushing():
            return
        n, t, each = ground_forces(twin.model, data, twin.frame)
        out.normal.append(n)
        out.tangential.append(t)
        loaded = [ft / fn for fn, ft in each if fn > LOADED * weight]
        out.worst_contact.append(max(loaded, default=0.0))

    twin.on_substep = record
    try:
        obs = twin.reset(jax.random.PRNGKey(seed), task.to_task())
        for _ in range(twin.cfg.episode_steps()):
            pushed = pushing()
            obs, _, terminated, truncated, m = twin.step(act(obs))
            if terminated or truncated or (pushed and m["stage"] != F.TAKEOFF):
                break
    finally:
        twin.on_substep = None
    return out


def summarize(forces: list[Forces], weight: float) -> dict:
    """Peaks and the share of normal impulse above ``SLIP_AT`` over a row's episodes."""
    net_peak, contact_peak, share = [], [], []
    for f in forces:
        n, t = np.asarray(f.normal), np.asarray(f.tangential)
        loaded = n > LOADED * weight
        ratio = np.where(loaded, t / np.maximum(n, 1e-9), 0.0)
        net_peak.append(float(ratio.max(initial=0.0)))
        contact_peak.append(float(max(f.worst_contact, default=0.0)))
        total = n[loaded].sum()
        share.append(float(n[loaded & (ratio > SLIP_AT)].sum() / total) if total > 0 else 0.0)
    return {"episodes": len(forces), "net_peak": float(np.mean(net_peak)),
            "net_peak_max": float(np.max(net_peak)), "contact_peak": float(np.mean(contact_peak)),
            "share_above": float(np.mean(share))}


def table_markdown(rows: list[tuple[str, float, dict]]) -> str:
    lines = ["| type | distance | episodes | net Ft / Fn, peak (mean; max) | one foot, peak (mean) | "
             f"impulse above {SLIP_AT} |", "|---|---|---|---|---|---|"]
    for kind, dist, s in rows:
        lines.append(f"| {kind} | {dist * 100:.0f} cm | {s['episodes']} | {s['net_peak']:.2f}; "
                     f"{s['net_peak_max']:.2f} | {s['contact_peak']:.2f} | {100 * s['share_above']:.0f}% |")
    return "\n".join(lines)


@dataclasses.dataclass
class TractionConfig:
    path: Annotated[Path, tyro.conf.Positional]
    """a run directory or an exported policy directory"""
    types: tuple[str, ...] = ("over", "down", "up")
    """task types"""
    distances: tuple[float, ...] = (0.4, 0.5, 0.6, 0.7)
    """target distances, m"""
    seeds: int = 10
    """noisy starts per task"""
    first_seed: int = REPORT_SEEDS.start
    """seed of the first start (default: the reporting seeds, docs/eval.md)"""


def run(cfg: TractionConfig) -> int:
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        policy = Policy(cfg.path)
        tasks = grid_tasks(cfg.types, cfg.distances, (0.06,), (0.06,))
    except (PolicyError, ValueError) as err:
        print(f"traction: {err}", file=sys.stderr)
        return 2
    twin = CpuLocustEnv(env_config_of(policy))
    weight = total_mass(twin.model) * 9.81
    rows = []
    for task in tasks:
        forces = [takeoff_forces(twin, policy, task, s, weight)
                  for s in range(cfg.first_seed, cfg.first_seed + cfg.seeds)]
        rows.append((task.kind, task.distance, summarize(forces, weight)))
    print(table_markdown(rows))
    return 0


def main() -> None:
    sys.exit(run_command(TractionConfig, run))


if __name__ == "__main__":
    main()
