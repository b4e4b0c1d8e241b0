"""``python -m locust_mjx.evaluate.energy``: the energy to travel the same distance, walking
against jumping, each policy replayed in CPU MuJoCo (docs/walking.md, "Energy: walking against
jumping").

    python -m locust_mjx.evaluate.energy --jump results/gpu_fast_c51_s1_h200/policy \\
        --walk results/cpu_walk --distances 0.5 0.7 --seeds 10 \\
        --json results/energy/energy.json --md results/energy/energy.md

The jump policy runs the ``over`` task (the published 6 cm obstacle, start and end on the same
plane) and the ``flat`` task at each distance; the walk policy runs ``flat`` with its own env
config. The saving is 1 - E_jump / E_walk per distance, and is marked not meaningful where
either side did not cover the distance on its feet.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from locust_mjx.constants import REPORT_SEEDS
from locust_mjx.core.cli_help import run_command
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import metrics as M
from locust_mjx.evaluate.evaluation import (
    check_mode,
    check_seeds,
    env_config_of,
    grid_tasks,
    mean_interval,
    run_episode,
)
from locust_mjx.evaluate.metrics import SUCCESS_ERROR, energy_per_10cm
from locust_mjx.evaluate.walking import run_walk_episode
from locust_mjx.learn.policy import Policy, PolicyError

FORMAT = "locust-mjx-energy/1"
JUMP_TASKS = ("over", "flat")
OBSTACLE = 0.06  # m: the published obstacle's height and depth

CRITERIA = {
    "jump reached": f"eval.py's success: the rest point within {100 * SUCCESS_ERROR:.0f}% of the "
                    "nominal distance from the target, no flip, no hit, not diverged",
    "walk reached": "the walking verdict 'walked' (locust_mjx.evaluate.metrics.walked: ends "
                    f"within {100 * M.WALK_REACH_M:.0f} cm of the target, no flip, support >= "
                    f"{M.WALK_MIN_SUPPORT}, lowest height >= {M.WALK_MIN_HEIGHT} of standing, >= "
                    f"{M.WALK_MIN_ALTERNATIONS} alternations)",
    "meaningful": "both sides of a saving have no flipped or diverged episode and every episode "
                  "covered at least min_cover of the nominal distance (start to rest)",
    "interval": "95% Student-t interval of the mean over the episodes; the saving's is the "
                "first-order (delta-method) propagation of the two means' intervals, "
                "independent, in quadrature: half-width = (E_jump / E_walk) * "
                "sqrt((h_jump / E_jump)^2 + (h_walk / E_walk)^2)",
}


@dataclass
class EnergyConfig:
    jump: Path
    """the jumping policy: a run directory or an exported policy directory"""
    walk: Path
    """the walking policy (trained with EnvConfig.mode 'walk')"""
    distances: tuple[float, ...] = (0.5, 0.7)
    """nominal distances to travel, m"""
    seeds: int = 10
    """noisy starts per task and distance"""
    first_seed: int = REPORT_SEEDS.start
    """seed of the first start (default: the reporting seeds, docs/eval.md)"""
    min_cover: float = 0.9
    """a side whose episode covered less than this share of the distance (start to rest) makes
    the saving not meaningful"""
    json: Path | None = None
    """write the rows, the savings and every episode here"""
    md: Path | None = None
    """write the tables here"""
    overwrite: bool = False
    """allow replacing existing --json and --md files"""


@dataclass(frozen=True)
class EnergyRecord:
    """One episode, whichever policy ran it."""

    policy: str  # "jump" or "walk"
    task: str  # "over" or "flat"
    distance_m: float  # nominal
    seed: int
    energy_j: float  # actuator work over the whole episode, the hold included
    travelled_m: float  # start to rest, horizontally
    reached: bool  # CRITERIA["jump reached"] or CRITERIA["walk reached"]
    flipped: bool
    diverged: bool = False

    @property
    def energy_per_10cm_j(self) -> float:
        return energy_per_10cm(self.energy_j, self.travelled_m)

    @property
    def energy_per_nominal_10cm_j(self) -> float:
        return self.energy_j / (self.distance_m / 0.1)


def _finite(values) -> np.ndarray:
    values = np.asarray(values, float)
    return values[np.isfinite(values)]


def _mean(values) -> float:
    values = _finite(values)
    return float(values.mean()) if values.size else float("nan")


def summarize_energy(records: list[EnergyRecord]) -> list[dict]:
    """Per policy, task and distance: episodes, reached, flips, diverged, mean travel and its
    share of the distance, the fewest episodes' share, and three energies (total, per 10 cm
    travelled, per 10 cm of the nominal distance), each a mean with its 95% interval (per 10 cm
    travelled over the episodes that moved at all)."""
    keys = sorted({(r.policy, r.task, r.distance_m) for r in records},
                  key=lambda k: (k[0] != "jump", k[1], k[2]))
    rows = []
    for policy, task, distance in keys:
        eps = [r for r in records if (r.policy, r.task, r.distance_m) == (policy, task, distance)]
        total = [r.energy_j for r in eps]
        per_travel = _finite([r.energy_per_10cm_j for r in eps])
        per_nominal = [r.energy_per_nominal_10cm_j for r in eps]
        cover = np.array([r.travelled_m for r in eps]) / distance
        rows.append({"policy": policy, "task": task, "distance_m": distance, "episodes": len(eps),
                     "reached": int(sum(r.reached for r in eps)),
                     "flips": int(sum(r.flipped for r in eps)),
                     "diverged": int(sum(r.diverged for r in eps)),
                     "mean_travelled_m": float(np.mean([r.travelled_m for r in eps])),
                     "mean_cover": float(cover.mean()), "min_cover": float(cover.min()),
                     "energy_j": _mean(total), "energy_ci95_j": mean_interval(total),
                     "energy_per_10cm_j": _mean(per_travel),
                     "energy_per_10cm_ci95_j": mean_interval(per_travel),
                     "energy_per_nominal_10cm_j": _mean(per_nominal),
                     "energy_per_nominal_10cm_ci95_j": mean_interval(per_nominal)})
    return rows


def ratio_saving(jump: float, jump_h: float, walk: float, walk_h: float) -> tuple[float, float]:
    """1 - jump / walk, and its half-width (CRITERIA["interval"]); nan where either is
    undefined."""
    if not (math.isfinite(jump) and math.isfinite(walk)) or walk == 0:
        return float("nan"), float("nan")
    ratio = jump / walk
    if jump == 0 or not (math.isfinite(jump_h) and math.isfinite(walk_h)):
        return 1 - ratio, float("nan")
    return 1 - ratio, abs(ratio) * math.hypot(jump_h / jump, walk_h / walk)


def shortfalls(row: dict, min_cover: float, records: list[EnergyRecord]) -> list[str]:
    """Why a row cannot stand for travelling its distance on foot or by a jump: flips,
    divergence, episodes that covered under ``min_cover`` of the distance (none where
    ``analysis.falls_short`` is False)."""
    who = "the walker" if row["policy"] == "walk" else f"the jumper ({row['task']})"
    n = row["episodes"]
    eps = [r for r in records
           if (r.policy, r.task, r.distance_m) == (row["policy"], row["task"], row["distance_m"])]
    short = sum(r.travelled_m < min_cover * r.distance_m for r in eps)
    out = []
    if row["flips"]:
        out.append(f"{who} flipped in {row['flips']} of {n} episodes")
    if row["diverged"]:
        out.append(f"{who} diverged in {row['diverged']} of {n} episodes")
    if short:
        out.append(f"{who} covered under {100 * min_cover:.0f}% of the distance in {short} of "
                   f"{n} episodes (mean {100 * row['mean_cover']:.0f}%)")
    return out


def savings(rows: list[dict], records: list[EnergyRecord], min_cover: float) -> list[dict]:
    """Per distance and jump task: the saving of the jump against the walk on flat ground at
    that distance, in total energy (the same nominal distance, so per 10 cm of it too) and per
    10 cm travelled, with whether the comparison is meaningful and, where not, why."""
    walks = {r["distance_m"]: r for r in rows if r["policy"] == "walk"}
    out = []
    for jump in (r for r in rows if r["policy"] == "jump"):
        walk = walks.get(jump["distance_m"])
        if walk is None:
            continue
        total, total_h = ratio_saving(jump["energy_j"], jump["energy_ci95_j"], walk["energy_j"],
                                      walk["energy_ci95_j"])
        per, per_h = ratio_saving(jump["energy_per_10cm_j"], jump["energy_per_10cm_ci95_j"],
                                  walk["energy_per_10cm_j"], walk["energy_per_10cm_ci95_j"])
        why = shortfalls(walk, min_cover, records) + shortfalls(jump, min_cover, records)
        out.append({"distance_m": jump["distance_m"], "jump_task": jump["task"],
                    "energy_jump_j": jump["energy_j"], "energy_walk_j": walk["energy_j"],
                    "saving": total, "saving_ci95": total_h,
                    "saving_per_10cm": per, "saving_per_10cm_ci95": per_h,
                    "meaningful": not why, "not_meaningful_because": why})
    return out


def _pm(value: float, half: float, unit: str = "", scale: float = 1.0, digits: int = 2) -> str:
    if not math.isfinite(value):
        return "-"
    text = f"{scale * value:.{digits}f}"
    if math.isfinite(half):
        text += f" ± {scale * half:.{digits}f}"
    return text + unit


def tables_markdown(rows: list[dict], saves: list[dict], min_cover: float) -> str:
    """The energy rows, the savings and one line per comparison that is not meaningful."""
    head = ("| policy | task | distance | episodes | reached | flips | travelled | energy "
            "| per 10 cm travelled | per 10 cm of distance |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(f"| {r['policy']} | {r['task']} | {100 * r['distance_m']:.0f} cm | "
                     f"{r['episodes']} | {r['reached']} | {r['flips']} | "
                     f"{r['mean_travelled_m']:.2f} m | "
                     f"{_pm(r['energy_j'], r['energy_ci95_j'], ' J')} | "
                     f"{_pm(r['energy_per_10cm_j'], r['energy_per_10cm_ci95_j'], ' J')} | "
                     f"{_pm(r['energy_per_nominal_10cm_j'], r['energy_per_nominal_10cm_ci95_j'], ' J')} |")
    lines += ["", "| distance | jump | E jump | E walk | saving | saving per 10 cm travelled "
              "| comparison |", "|---|---|---|---|---|---|---|"]
    for s in saves:
        lines.append(f"| {100 * s['distance_m']:.0f} cm | {s['jump_task']} | "
                     f"{s['energy_jump_j']:.2f} J | {s['energy_walk_j']:.2f} J | "
                     f"{_pm(s['saving'], s['saving_ci95'], '%', 100, 0)} | "
                     f"{_pm(s['saving_per_10cm'], s['saving_per_10cm_ci95'], '%', 100, 0)} | "
                     f"{'meaningful' if s['meaningful'] else 'NOT MEANINGFUL'} |")
    notes = [f"- {100 * s['distance_m']:.0f} cm, {s['jump_task']}: not meaningful: "
             + "; ".join(s["not_meaningful_because"]) for s in saves if not s["meaningful"]]
    if notes:
        walker = any(w.startswith("the walker") for s in saves for w in s["not_meaningful_because"])
        lines += ["", "**The walker did not walk the distance**: these savings do not test walking "
                  "against jumping." if walker else "**Some comparisons are not meaningful**:",
                  *notes]
    lines += ["", f"Reached: jump, {CRITERIA['jump reached']}; walk, {CRITERIA['walk reached']}. "
              f"Meaningful: {CRITERIA['meaningful'].replace('min_cover', f'{100 * min_cover:.0f}%')}. "
              f"Saving = 1 - E_jump / E_walk; ± is the {CRITERIA['interval']}."]
    return "\n".join(lines)


def jump_records(policy: Policy, distances, seeds: range) -> list[EnergyRecord]:
    twin = CpuLocustEnv(env_config_of(policy))
    out = []
    for task in grid_tasks(JUMP_TASKS, distances, (OBSTACLE,), (OBSTACLE,)):
        for seed in seeds:
            m = run_episode(twin, policy, task, seed).metrics
            out.append(EnergyRecord("jump", task.kind, task.distance, seed, m.energy_j,
                                    m.travelled_m, m.success, m.flipped, m.diverged))
    return out


def walk_records(policy: Policy, distances, seeds: range) -> list[EnergyRecord]:
    twin = CpuLocustEnv(env_config_of(policy))
    out = []
    for d in distances:
        task = FixedTask("flat", d)
        for seed in seeds:  # Policy(obs) refuses observations of another size
            m = run_walk_episode(twin, policy, task, seed)
            out.append(EnergyRecord("walk", "flat", d, seed, m.energy_j, m.travelled_m, m.walked,
                                    m.flipped, m.diverged))
    return out


def _clean(value):
    """JSON without NaN (not valid JSON): nan becomes null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def run(cfg: EnergyConfig) -> int:
    for out in (cfg.json, cfg.md):
        if out is not None and out.exists() and not cfg.overwrite:
            print(f"energy: {out} exists; pass --overwrite to replace it", file=sys.stderr)
            return 2
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        if not 0 < cfg.min_cover <= 1:
            raise ValueError(f"--min-cover {cfg.min_cover}: give a share in (0, 1]")
        for d in cfg.distances:
            FixedTask("flat", d)  # a distance out of range, named before any episode
        policies = {}
        for option, path, mode in (("--jump", cfg.jump, "jump"), ("--walk", cfg.walk, "walk")):
            try:
                policies[mode] = Policy(path)
            except PolicyError as err:
                raise PolicyError(f"{option}: {err}") from err
            check_mode(policies[mode], path, mode, option)
        seeds = range(cfg.first_seed, cfg.first_seed + cfg.seeds)
        records = (jump_records(policies["jump"], cfg.distances, seeds)
                   + walk_records(policies["walk"], cfg.distances, seeds))
    except (PolicyError, ValueError) as err:
        print(f"energy: {err}", file=sys.stderr)
        return 2
    rows = summarize_energy(records)
    saves = savings(rows, records, cfg.min_cover)
    text = tables_markdown(rows, saves, cfg.min_cover)
    print(text)
    header = (f"Jump: `{cfg.jump}`; walk: `{cfg.walk}`; seeds {seeds.start}-{seeds.stop - 1}, "
              "each policy replayed in CPU MuJoCo with its own env config (hold included).\n\n")
    if cfg.md is not None:
        cfg.md.parent.mkdir(parents=True, exist_ok=True)
        cfg.md.write_text(header + text + "\n")
    if cfg.json is not None:
        cfg.json.parent.mkdir(parents=True, exist_ok=True)
        cfg.json.write_text(json.dumps(_clean({
            "format": FORMAT, "jump": str(cfg.jump), "walk": str(cfg.walk),
            "seeds": [seeds.start, seeds.stop - 1], "min_cover": cfg.min_cover,
            "criteria": CRITERIA, "rows": rows, "savings": saves,
            "episodes": [{**asdict(r), "energy_per_10cm_j": r.energy_per_10cm_j,
                          "energy_per_nominal_10cm_j": r.energy_per_nominal_10cm_j}
                         for r in records]}), indent=1))
    return 0


def main() -> None:
    sys.exit(run_command(EnergyConfig, run))


if __name__ == "__main__":
    main()
