"""Time to target: every wall-clock snapshot of a run (``policy-time/``, ``snapshot_every_s``)
replayed in CPU MuJoCo on fresh starts, against GPU wall clock and env steps.

    python -m locust_mjx.run.curve RUN_DIR --seeds 5 --out RUN_DIR/curve

Writes ``curve.json`` (per snapshot: wall seconds, env steps, rows at the target, mean landing
error and the summary rows) and ``curve.png`` (rows at the target and mean error against wall
clock and against env steps). The starts are the reporting seeds by default: the curve selects
nothing.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from locust_mjx.constants import REPORT_SEEDS
from locust_mjx.core.cli_help import run_command
from locust_mjx.evaluate.analysis import meets_target
from locust_mjx.evaluate.evaluation import check_seeds, grid_tasks, run_grid, summarize
from locust_mjx.learn.policy import Policy, PolicyError
from locust_mjx.run.layout import TIME_DIR


@dataclass
class CurveConfig:
    run_dir: Annotated[Path, tyro.conf.Positional]
    """a run directory with policy-time/ snapshots"""
    out: Path
    """directory for curve.json and curve.png"""
    types: tuple[str, ...] = ("over", "down", "up")
    """task types"""
    distances: tuple[float, ...] = (0.4, 0.5, 0.6, 0.7)
    """target distances, m"""
    seeds: int = 5
    """noisy starts per task and snapshot"""
    first_seed: int = REPORT_SEEDS.start
    """seed of the first start (default: the reporting seeds)"""
    overwrite: bool = False
    """allow replacing an existing curve.json"""


def snapshots(run_dir: Path) -> list[tuple[float, int, Path]]:
    """(wall seconds, env steps, directory) of every snapshot, in time order."""
    found = []
    for d in sorted((Path(run_dir) / TIME_DIR).glob("*-*")):
        wall, _, steps = d.name.partition("-")
        try:
            found.append((float(wall), int(steps), d))
        except ValueError:
            continue  # not one of ours
    if not found:
        raise ValueError(f"{run_dir} has no {TIME_DIR}/ snapshots: train with "
                         "--snapshot-every-s 60 (the gpu and fast presets do)")
    return sorted(found)


def measure(cfg: CurveConfig) -> list[dict]:
    tasks = grid_tasks(cfg.types, cfg.distances, (0.06,), (0.06,))
    points = []
    for wall, steps, d in snapshots(cfg.run_dir):
        rows = summarize(run_grid(Policy(d), tasks, cfg.seeds, first_seed=cfg.first_seed))
        at = sum(bool(meets_target(r)) for r in rows)
        mean = float(np.mean([r["mean_error_cm"] for r in rows]))
        print(f"{wall:7.0f} s {steps:>11} env steps: {at} / {len(rows)} rows at the target, "
              f"{mean:.2f} cm", flush=True)
        points.append({"wall_s": wall, "env_steps": steps, "rows_at_target": at,
                       "mean_error_cm": mean, "rows": rows})
    return points


def plot(points: list[dict], n_rows: int):
    from locust_mjx.evaluate.analysis import plot_curve_points

    return plot_curve_points({"": points}, n_rows)


def run(cfg: CurveConfig) -> int:
    target = cfg.out / "curve.json"
    if target.exists() and not cfg.overwrite:
        print(f"curve: {target} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        points = measure(cfg)
    except (PolicyError, ValueError) as err:
        print(f"curve: {err}", file=sys.stderr)
        return 2
    cfg.out.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps({"run": str(cfg.run_dir), "seeds": [cfg.first_seed,
                                  cfg.first_seed + cfg.seeds - 1], "points": points}, indent=1))
    plot(points, len(points[0]["rows"])).savefig(cfg.out / "curve.png", dpi=100,
                                                 bbox_inches="tight")
    print(f"wrote {target} and {cfg.out / 'curve.png'}")
    return 0


def main() -> None:
    sys.exit(run_command(CurveConfig, run))


if __name__ == "__main__":
    main()
