"""Choose among a run's kept policies in CPU MuJoCo.

The in-training evaluation ranks policies on a few noisy MJX starts per task, and its ranking
moves a lot from one evaluation to the next (docs/results.md). This replays every candidate
(a run's ``policy-best/``, ``policy/`` and ``policy-top/*``, or exported policy directories)
on the same grid and the same starts in the CPU MuJoCo twin, and ranks them by the rows at the
accuracy target, then by the mean landing error. Its default starts (seeds 3000 and on) are
none of the reported tables' (0-9, 500-509, 2000-2009) or the aim fits' (1000-1095), so that
the policy picked here is then measured on episodes the pick did not see. Policies with the
same parameters (``policy-best/`` is always one of ``policy-top/``) are replayed once.

    python -m locust_mjx.run.pick runs/x --types over down up --distances 0.4 0.5 0.6 0.7
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from locust_mjx.core.cli_help import run_command
from locust_mjx.evaluate.analysis import meets_target
from locust_mjx.evaluate.evaluation import (
    check_seeds,
    grid_tasks,
    refuse_reporting_seeds,
    run_grid,
    summarize,
)
from locust_mjx.learn.policy import JSON_NAME, PARAMS_NAME, Policy, PolicyError
from locust_mjx.run.layout import BEST_DIR, TOP_DIR, top_dirs


@dataclass
class PickConfig:
    paths: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """run directories (their policy-best/, policy/ and policy-top/*) or exported policies"""
    types: tuple[str, ...] = ("over", "down", "up")
    """task types: flat, over, down, up"""
    distances: tuple[float, ...] = (0.4, 0.5, 0.6, 0.7)
    """target distances, m"""
    heights: tuple[float, ...] = (0.06,)
    """obstacle / platform heights, m"""
    seeds: int = 10
    """noisy initial states per task"""
    first_seed: int = 3000
    """seed of the first start: apart from the reported tables' and the aim fits' by default"""
    json: Path | None = None
    """write each candidate's rows and the ranking here"""
    overwrite: bool = False
    """allow replacing an existing --json file"""


@dataclass(frozen=True)
class Candidate:
    path: Path
    rows: list[dict]  # summarize()'s rows, each with "at_target"
    same_as: tuple[Path, ...] = ()  # other candidates with the same parameters

    @property
    def at_target(self) -> int:
        return sum(r["at_target"] for r in self.rows)

    @property
    def mean_error_cm(self) -> float:
        return float(np.mean([r["mean_error_cm"] for r in self.rows]))

    def rank_key(self) -> tuple[int, float]:
        """Larger is better: more rows at the target, then a smaller mean landing error."""
        return self.at_target, -self.mean_error_cm

    def to_dict(self) -> dict:
        return {"path": str(self.path), "same_as": [str(p) for p in self.same_as],
                "rows_at_target": self.at_target, "mean_error_cm": self.mean_error_cm,
                "rows": self.rows}


def candidates(path: Path) -> list[Path]:
    """The exported policies under ``path``: itself, or a run directory's kept ones."""
    if (path / JSON_NAME).is_file():
        return [path]
    kept = [path / BEST_DIR, path / "policy", *top_dirs(path)]
    found = [p for p in kept if (p / JSON_NAME).is_file()]
    if not found:
        raise PolicyError(f"{path}: no exported policy there, and no {BEST_DIR}/, policy/ or "
                          f"{TOP_DIR}/* in it")
    return found


def distinct(paths: list[Path]) -> dict[Path, tuple[Path, ...]]:
    """The paths whose parameters differ (the first of each), each with its duplicates."""
    groups: dict[str, list[Path]] = {}
    for path in paths:
        digest = hashlib.sha256((path / PARAMS_NAME).read_bytes()).hexdigest()
        groups.setdefault(digest, []).append(path)
    return {group[0]: tuple(group[1:]) for group in groups.values()}


def measure(path: Path, policy: Policy, tasks, cfg: PickConfig,
            same_as: tuple[Path, ...] = ()) -> Candidate:
    rows = summarize(run_grid(policy, tasks, cfg.seeds, first_seed=cfg.first_seed))
    for r in rows:
        r["at_target"] = meets_target(r)
    return Candidate(path, rows, same_as)


def ranked(found: list[Candidate]) -> list[Candidate]:
    """Best first; a tie keeps the order the candidates were given in."""
    return sorted(found, key=Candidate.rank_key, reverse=True)


def print_ranking(order: list[Candidate], n_rows: int) -> None:
    print(f"{'rank':>4} {'at target':>9} {'mean cm':>8} {'worst row cm':>12} {'max cm':>7} "
          f"{'flips':>5} {'hits':>4}  policy")
    for i, c in enumerate(order, 1):
        worst = max(r["mean_error_cm"] for r in c.rows)
        largest = max(r["max_error_cm"] for r in c.rows)
        flips, hits = (sum(r[k] for r in c.rows) for k in ("flips", "hits"))
        print(f"{i:>4} {c.at_target:>4} / {n_rows:<2} {c.mean_error_cm:>8.2f} {worst:>12.2f} "
              f"{largest:>7.2f} {flips:>5} {hits:>4}  {c.path}"
              + "".join(f" = {p}" for p in c.same_as))


def run(cfg: PickConfig) -> int:
    if cfg.json is not None and cfg.json.exists() and not cfg.overwrite:
        print(f"pick: {cfg.json} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        refuse_reporting_seeds(cfg.first_seed, cfg.seeds, "pick")
        paths = [p for path in cfg.paths for p in candidates(path)]
        tasks = grid_tasks(cfg.types, cfg.distances, cfg.heights, (0.06,))
        # every candidate loads (and a broken one is named) before the first replay
        loaded = {path: Policy(path) for path in paths}
        unique = distinct(paths)
        order = ranked([measure(path, loaded[path], tasks, cfg, dup) for path, dup in unique.items()])
    except (PolicyError, ValueError) as err:
        print(f"pick: {err}", file=sys.stderr)
        return 2
    print_ranking(order, len(tasks))
    if cfg.json is not None:
        cfg.json.parent.mkdir(parents=True, exist_ok=True)
        grid = {"types": cfg.types, "distances": cfg.distances, "heights": cfg.heights,
                "seeds": [cfg.first_seed, cfg.first_seed + cfg.seeds - 1]}
        cfg.json.write_text(json.dumps({**grid, "ranking": [c.to_dict() for c in order]},
                                       indent=2))
    return 0


def main(argv=None) -> int:
    return run_command(PickConfig, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
