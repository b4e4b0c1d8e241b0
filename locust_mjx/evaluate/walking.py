"""``python -m locust_mjx.evaluate.walking``: a walking policy replayed in CPU MuJoCo on flat
ground, each episode judged as a walk (:func:`locust_mjx.evaluate.metrics.walk_metrics`:
reached, flipped, support, body height, alternations, energy; docs/walking.md)."""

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
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate.evaluation import check_mode, check_seeds, env_config_of, record_episode
from locust_mjx.evaluate.metrics import WalkMetrics, walk_metrics
from locust_mjx.learn.policy import Policy, PolicyError


@dataclass
class WalkEvalConfig:
    path: Annotated[Path, tyro.conf.Positional]
    """a run directory or an exported policy directory"""
    distances: tuple[float, ...] = (0.5, 0.7)
    """target distances on flat ground, m"""
    seeds: int = 10
    """noisy initial states per distance"""
    first_seed: int = REPORT_SEEDS.start
    """seed of the first noisy start (default: the seeds kept for reporting, docs/eval.md)"""
    json: Path | None = None
    """write every episode and the summary here"""
    overwrite: bool = False
    """allow replacing an existing JSON"""


def run_walk_episode(twin: CpuLocustEnv, act, task: FixedTask, seed: int) -> WalkMetrics:
    """One deterministic episode of ``act`` (observation -> action) in ``twin``, judged as a walk."""
    traj, info = record_episode(twin, act, task, seed)
    start = info["start_pos"]
    return walk_metrics(traj["pos"], traj["rpy"], traj["feet"], traj["energy"], info["target_pos"],
                        start, float(start[2]), twin.frame.home_z, env_flipped=traj["env_flipped"],
                        nonfinite=traj["nonfinite"])


def summarize_walks(episodes: list[tuple[float, int, WalkMetrics]]) -> list[dict]:
    """Per distance: episodes, walked, flips, the mean end error, travel, body height (mean of
    the episodes' means, lowest of their lows), support, alternations and energy per 10 cm."""
    rows = []
    for distance in sorted({d for d, _, _ in episodes}):
        ms = [m for d, _, m in episodes if d == distance]

        def mean(name, of=ms):
            return float(np.nanmean([getattr(m, name) for m in of]))

        rows.append({"distance_m": distance, "episodes": len(ms),
                     "walked": int(sum(m.walked for m in ms)),
                     "flips": int(sum(m.flipped for m in ms)),
                     "diverged": int(sum(m.diverged for m in ms)),
                     "mean_error_cm": mean("error_cm"), "mean_travelled_m": mean("travelled_m"),
                     "mean_height": mean("mean_height"),
                     "min_height": float(min(m.min_height for m in ms)),
                     "mean_support": mean("support"), "mean_alternations": mean("alternations"),
                     "mean_energy_per_10cm_j": mean("energy_per_10cm_j")})
    return rows


def table_markdown(rows: list[dict]) -> str:
    head = ("| distance | episodes | walked | flips | mean error | travelled | body height mean "
            "| body height min | support | alternations | energy per 10 cm |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(f"| {100 * r['distance_m']:.0f} cm | {r['episodes']} | {r['walked']} | "
                     f"{r['flips']} | {r['mean_error_cm']:.1f} cm | {r['mean_travelled_m']:.2f} m | "
                     f"{r['mean_height']:.2f} | {r['min_height']:.2f} | {r['mean_support']:.3f} | "
                     f"{r['mean_alternations']:.1f} | {r['mean_energy_per_10cm_j']:.2f} J |")
    return "\n".join(lines)


def run(cfg: WalkEvalConfig) -> int:
    if cfg.json is not None and cfg.json.exists() and not cfg.overwrite:
        print(f"walking: {cfg.json} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        policy = Policy(cfg.path)
        check_mode(policy, cfg.path, "walk")
        env_cfg = env_config_of(policy)
        tasks = [FixedTask("flat", d) for d in cfg.distances]
        twin = CpuLocustEnv(env_cfg)
        episodes = [(task.distance, seed, run_walk_episode(twin, policy, task, seed))
                    for task in tasks for seed in range(cfg.first_seed, cfg.first_seed + cfg.seeds)]
    except (PolicyError, ValueError) as err:
        print(f"walking: {err}", file=sys.stderr)
        return 2
    rows = summarize_walks(episodes)
    print(table_markdown(rows))
    if cfg.json is not None:
        cfg.json.parent.mkdir(parents=True, exist_ok=True)
        cfg.json.write_text(json.dumps({
            "policy": str(cfg.path), "summary": rows,
            "episodes": [{"distance_m": d, "seed": s, **m.to_dict()} for d, s, m in episodes]},
            indent=1))
    return 0


def main() -> None:
    sys.exit(run_command(WalkEvalConfig, run))


if __name__ == "__main__":
    main()
