"""The robustness grid: a policy replayed in CPU MuJoCo with each physics factor at both ends of
its training range and at nominal, over the accuracy grid (docs/robustness.md).

    python -m locust_mjx.evaluate.robustness POLICY --out results/robustness     # 12 rows x 10 seeds
    python -m locust_mjx.evaluate.robustness POLICY --types over --distances 0.5 --seeds 2 --out /tmp/r

Writes ``robustness.json`` (every condition's summary rows), ``robustness.md`` (rows at the
target and mean error per condition, and the cells that miss) and ``robustness.png`` (mean
landing error against each factor, one line per task type).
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
from locust_mjx.env.config import PhysicsRanges
from locust_mjx.evaluate.analysis import meets_target
from locust_mjx.evaluate.evaluation import check_seeds, env_config_of, grid_tasks, run_grid, summarize
from locust_mjx.learn.policy import Policy, PolicyError

# (field of PhysicsRanges, label, the ends the grid sets): the ends of issue-stated ranges
FACTORS = (("mass_scale", "mass x", (0.85, 1.15)), ("friction", "friction", (0.5, 1.4)),
           ("motor_scale", "motor x", (0.9, 1.1)), ("damping_scale", "damping x", (0.8, 1.2)),
           ("armature_scale", "armature x", (0.8, 1.2)), ("latency_steps", "latency steps", (1,)))


@dataclass(frozen=True)
class Condition:
    """One physics of the grid: nominal, or one factor set to ``value``."""

    factor: str | None
    value: float | None

    @property
    def name(self) -> str:
        if self.factor is None:
            return "nominal"
        label = next(lab for f, lab, _ in FACTORS if f == self.factor)
        return f"{label} {self.value:g}"

    def physics(self) -> PhysicsRanges:
        if self.factor is None:
            return PhysicsRanges()
        return PhysicsRanges.fixed(**{self.factor: self.value})


def conditions() -> list[Condition]:
    return [Condition(None, None)] + [Condition(f, v) for f, _, ends in FACTORS for v in ends]


@dataclass
class RobustnessConfig:
    path: Annotated[Path, tyro.conf.Positional]
    """a run directory or an exported policy directory"""
    out: Path
    """directory for robustness.json, robustness.md and robustness.png"""
    types: tuple[str, ...] = ("over", "down", "up")
    """task types"""
    distances: tuple[float, ...] = (0.4, 0.5, 0.6, 0.7)
    """target distances, m"""
    seeds: int = 10
    """noisy starts per task and condition"""
    first_seed: int = REPORT_SEEDS.start
    """seed of the first start (default: the reporting seeds, docs/eval.md)"""
    overwrite: bool = False
    """allow replacing an existing robustness.json in --out"""


def measure(policy, cfg: RobustnessConfig) -> dict[str, list[dict]]:
    """Every condition's summary rows (evaluation.summarize), each row with ``at_target``."""
    tasks = grid_tasks(cfg.types, cfg.distances, (0.06,), (0.06,))
    out = {}
    for cond in conditions():
        rows = summarize(run_grid(policy, tasks, cfg.seeds, env_config_of(policy, cond.physics()),
                                  first_seed=cfg.first_seed))
        for r in rows:
            r["at_target"] = bool(meets_target(r))
        out[cond.name] = rows
        print(f"{cond.name:>18}: {sum(r['at_target'] for r in rows)} / {len(rows)} rows at the "
              f"target, mean error {np.mean([r['mean_error_cm'] for r in rows]):.2f} cm",
              flush=True)
    return out


def table_markdown(results: dict[str, list[dict]]) -> str:
    """Per condition: rows at the target (and which), mean error, the worst row, flips and hits;
    then how many cells of the grid miss."""
    n = len(next(iter(results.values())))
    lines = ["| physics | rows at target | which | mean error | worst row | flips | hits |",
             "|---|---|---|---|---|---|---|"]
    for name, rows in results.items():
        worst = max(rows, key=lambda r: r["mean_error_cm"])
        met = [f"{r['type']} {100 * r['distance_m']:.0f}" for r in rows if r["at_target"]]
        lines.append(f"| {name} | {len(met)} / {n} | {', '.join(met) or '-'} | "
                     f"{np.mean([r['mean_error_cm'] for r in rows]):.2f} cm | {worst['type']} "
                     f"{100 * worst['distance_m']:.0f} cm, {worst['mean_error_cm']:.2f} cm | "
                     f"{sum(r['flips'] for r in rows)} | {sum(r['hits'] for r in rows)} |")
    cells = sum(len(rows) for rows in results.values())
    missed = sum(not r["at_target"] for rows in results.values() for r in rows)
    return "\n".join(lines) + f"\n\n{missed} of {cells} cells miss the target."


def comparison_markdown(named: dict[str, dict[str, list[dict]]]) -> str:
    """Several policies' grids side by side (each ``conditions`` of a robustness.json, by a name
    of the caller's): per condition and policy, the mean error over the grid, the rows at the
    target and the flips; then each policy's cells that miss."""
    names = list(named)
    first = named[names[0]]

    def tasks(grid):
        return {cond: [(r["type"], r["distance_m"]) for r in rows] for cond, rows in grid.items()}

    for name in names[1:]:
        if list(named[name]) != list(first):
            raise ValueError(f"the robustness grids of {names[0]} and {name} have different "
                             "conditions: run both with the same version of this command")
        if tasks(named[name]) != tasks(first):
            raise ValueError(f"the robustness grids of {names[0]} and {name} have different "
                             "rows: run both with the same --types and --distances")
    lines = ["| physics | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for cond in first:
        cells = []
        for name in names:
            rows = named[name][cond]
            met = sum(bool(r["at_target"]) for r in rows)
            cells.append(f"{np.mean([r['mean_error_cm'] for r in rows]):.2f} cm, {met} / "
                         f"{len(rows)}, {sum(r['flips'] for r in rows)} flips")
        lines.append(f"| {cond} | " + " | ".join(cells) + " |")
    missed = [f"{name}: {sum(not r['at_target'] for rows in named[name].values() for r in rows)}"
              f" of {sum(len(rows) for rows in named[name].values())}" for name in names]
    return "\n".join(lines) + "\n\nCells that miss the target: " + "; ".join(missed) + "."


def plot(results: dict[str, list[dict]]):
    """Mean landing error against each factor, nominal included, one line per task type."""
    import matplotlib.pyplot as plt

    nominal = results["nominal"]
    kinds = sorted({r["type"] for r in nominal})
    fig, axes = plt.subplots(1, len(FACTORS), figsize=(3 * len(FACTORS), 3), sharey=True)
    for ax, (field, label, ends) in zip(axes, FACTORS, strict=True):
        base = getattr(PhysicsRanges(), field)[0]
        xs = sorted({base, *ends})
        for kind in kinds:
            ys = []
            for x in xs:
                rows = nominal if x == base else results[Condition(field, x).name]
                ys.append(np.mean([r["mean_error_cm"] for r in rows if r["type"] == kind]))
            ax.plot(xs, ys, marker="o", label=kind)
        ax.set(xlabel=label)
    axes[0].set(ylabel="mean landing error (cm)")
    axes[0].axhline(3.0, color="grey", lw=0.8, ls="--")
    axes[-1].legend()
    fig.tight_layout()
    return fig


def run(cfg: RobustnessConfig) -> int:
    target = cfg.out / "robustness.json"
    if target.exists() and not cfg.overwrite:
        print(f"robustness: {target} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        policy = Policy(cfg.path)
        results = measure(policy, cfg)
    except (PolicyError, ValueError) as err:
        print(f"robustness: {err}", file=sys.stderr)
        return 2
    cfg.out.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps({"policy": str(cfg.path), "seeds": [cfg.first_seed,
                                  cfg.first_seed + cfg.seeds - 1], "conditions": results},
                                 indent=1))
    table = table_markdown(results)
    (cfg.out / "robustness.md").write_text(table + "\n")
    plot(results).savefig(cfg.out / "robustness.png", dpi=100, bbox_inches="tight")
    print(table)
    print(f"wrote {target}, {cfg.out / 'robustness.md'} and {cfg.out / 'robustness.png'}")
    return 0


def main() -> None:
    sys.exit(run_command(RobustnessConfig, run))


if __name__ == "__main__":
    main()
