"""How many contacts a policy's jumps touch with at once, at every physics substep in CPU MuJoCo:
what EnvConfig.max_contacts (the contacts MJX's JAX back end keeps for its solver) must hold.

    python -m locust_mjx.evaluate.contact_count POLICY [--types over down up]
        [--distances ...] [--seeds 4] [--first-seed 2000] [--cap 24] [--json FILE]

CPU MuJoCo's broadphase lists only the contacts that touch; MJX computes every candidate and
keeps the ``max_contacts`` deepest. While no more than the cap touch, the cap keeps every one
that pushes. Per row: the most contacts at once over its episodes, the 99.9th percentile over
its substeps, and the substeps above ``--cap``. The default starts (2000 on) are apart from the
reporting seeds, as this sizes a training setting.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from locust_mjx.core.cli_help import run_command
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.evaluate.evaluation import (
    check_mode,
    check_seeds,
    env_config_of,
    grid_tasks,
    refuse_reporting_seeds,
    run_episode,
)
from locust_mjx.learn.policy import Policy, PolicyError


def episode_counts(twin: CpuLocustEnv, policy, task, seed: int) -> np.ndarray:
    """The number of contacts after every physics substep of one deterministic episode."""
    counts: list[int] = []
    twin.on_substep = lambda data: counts.append(int(data.ncon))
    try:
        run_episode(twin, policy, task, seed)
    finally:
        twin.on_substep = None
    return np.asarray(counts)


def summarize(counts: list[np.ndarray], cap: int) -> dict:
    every = np.concatenate(counts)
    return {"episodes": len(counts), "substeps": int(every.size), "max": int(every.max()),
            "p999": float(np.percentile(every, 99.9)), "above_cap": int((every > cap).sum()),
            "histogram": np.bincount(every).tolist()}


def table_markdown(rows: list[dict], cap: int) -> str:
    lines = ["| type | distance | episodes | substeps | most at once | 99.9th percentile | "
             f"substeps above {cap} |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['type']} | {r['distance'] * 100:.0f} cm | {r['episodes']} | "
                     f"{r['substeps']} | {r['max']} | {r['p999']:.0f} | {r['above_cap']} |")
    return "\n".join(lines)


@dataclasses.dataclass
class ContactCountConfig:
    path: Annotated[Path, tyro.conf.Positional]
    """a run directory or an exported policy directory"""
    types: tuple[str, ...] = ("over", "down", "up")
    """task types"""
    distances: tuple[float, ...] = (0.4, 0.5, 0.6, 0.7)
    """target distances, m"""
    seeds: int = 4
    """noisy starts per task"""
    first_seed: int = 2000
    """seed of the first start (outside the reporting seeds, which this refuses)"""
    cap: int = EnvConfig.max_contacts
    """the cap whose excess is counted (default: EnvConfig.max_contacts)"""
    json: Path | None = None
    """also write every row, its histogram of contacts per substep included"""


def run(cfg: ContactCountConfig) -> int:
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        refuse_reporting_seeds(cfg.first_seed, cfg.seeds, "contact_count")
        if cfg.cap < 1:
            raise ValueError(f"--cap {cfg.cap}: give a whole number >= 1")
        if cfg.json is not None and cfg.json.exists():
            raise ValueError(f"--json {cfg.json} exists: remove it or name another file")
        policy = Policy(cfg.path)
        check_mode(policy, cfg.path, "jump")
        tasks = grid_tasks(cfg.types, cfg.distances)
    except (PolicyError, ValueError) as err:
        print(f"contact_count: {err}", file=sys.stderr)
        return 2
    twin = CpuLocustEnv(env_config_of(policy))
    rows = []
    for task in tasks:
        counts = [episode_counts(twin, policy, task, s)
                  for s in range(cfg.first_seed, cfg.first_seed + cfg.seeds)]
        rows.append({"type": task.kind, "distance": task.distance,
                     **summarize(counts, cfg.cap)})
    print(table_markdown(rows, cfg.cap))
    if cfg.json is not None:
        cfg.json.parent.mkdir(parents=True, exist_ok=True)
        cfg.json.write_text(json.dumps({"policy": str(cfg.path), "cap": cfg.cap,
                                        "first_seed": cfg.first_seed, "rows": rows}, indent=1))
    return 0


def main() -> None:
    sys.exit(run_command(ContactCountConfig, run))


if __name__ == "__main__":
    main()
