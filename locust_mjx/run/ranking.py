"""Which of a run's policies it keeps: ranking its in-training evaluations, and keeping the best
one in ``policy-best/`` and the ``keep_top`` best in ``policy-top/<env steps>/``.

Off-policy training moves the greedy policy between evaluations (the landing error can double
from one to the next), so the latest policy is not the best one a run made; every kept policy is
written beside the old one and swapped in, so a run killed mid-write keeps complete ones."""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from locust_mjx.run.layout import BEST_DIR, TOP_DIR, top_dirs

BEST_KEYS = ("epoch", "env_steps", "eval/tasks_at_target", "eval/worst_task_error_cm",
             "eval/landing_error_cm", "eval/max_landing_error_cm", "eval/flips", "eval/nonfinite")


def eval_score(metrics: dict) -> tuple[float, float]:
    """Higher is better: more eval tasks at the accuracy target, then a smaller worst task error.
    An evaluation with a diverged episode, or without a finite error, ranks below every other."""
    worst = metrics["eval/worst_task_error_cm"]
    if metrics.get("eval/nonfinite", 0) > 0 or not math.isfinite(worst):
        return -math.inf, -math.inf
    return metrics["eval/tasks_at_target"], -worst


def best_so_far(run_dir: Path) -> tuple[float, float] | None:
    """The score of the run's ``policy-best/``, or None where it has none."""
    path = run_dir / BEST_DIR / "policy.json"
    if not path.is_file():
        return None
    try:
        return eval_score(json.loads(path.read_text())["selected"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path} is corrupt or has no 'selected' block ({err!r}): move "
                         f"{path.parent} aside to let this run choose its best policy again") from err


def read_top(run_dir: Path) -> dict[str, tuple[float, float]]:
    """The score of each policy kept in the run's ``policy-top/``, by directory name."""
    scores = {}
    for path in (d / "policy.json" for d in top_dirs(run_dir)):
        if not path.is_file():
            continue
        try:
            scores[path.parent.name] = eval_score(json.loads(path.read_text())["selected"])
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path} is corrupt or has no 'selected' block ({err!r}): move "
                             f"{path.parent} aside to let this run keep its top policies "
                             "again") from err
    return scores


class Kept:
    """The policies a run keeps, by score: ``best`` the score of ``policy-best/`` (None while
    there is none), ``top`` the score of each ``policy-top/`` directory by name. ``export(carry,
    directory, selected)`` writes the carry's policy into ``directory`` of the run (relative to
    it), with the evaluation ``selected`` that chose it."""

    def __init__(self, run_dir: Path, keep_top: int, export: Callable[[Any, str, dict], Path]):
        self.run_dir, self.keep_top, self.export = run_dir, keep_top, export
        # read before any training, so that a damaged policy-best/ stops a resume at once
        self.best = best_so_far(run_dir)
        self.top = read_top(run_dir)

    def _export_swapped(self, carry, directory: Path, metrics: dict) -> None:
        """Export beside ``directory`` and swap it in, so that a run killed mid-write keeps a
        complete policy there."""
        tmp, old = (directory.with_name(directory.name + ext) for ext in (".tmp", ".old"))
        for leftover in (tmp, old):
            shutil.rmtree(leftover, ignore_errors=True)
        self.export(carry, str(tmp.relative_to(self.run_dir)), {k: metrics[k] for k in BEST_KEYS})
        if directory.exists():
            directory.rename(old)
        tmp.rename(directory)
        shutil.rmtree(old, ignore_errors=True)

    def keep_if_top(self, carry, metrics: dict) -> None:
        """Keep this evaluation's policy in ``policy-top/<env steps>/`` while it ranks among the
        run's ``keep_top`` best (a tie with the worst kept one leaves the earlier one), and drop
        the one it pushes out."""
        score = eval_score(metrics)
        n = self.keep_top
        if n == 0 or score[0] == -math.inf:
            return
        name = f"{int(metrics['env_steps']):012d}"
        others = {k: v for k, v in self.top.items() if k != name}
        if len(others) >= n and score <= min(others.values()):
            return
        self._export_swapped(carry, self.run_dir / TOP_DIR / name, metrics)
        self.top = {**others, name: score}
        while len(self.top) > n:
            # of equal scores the latest goes first, so that a tie keeps the earlier one
            worst = min(self.top, key=lambda k: (self.top[k], -int(k)))
            self._drop_top(worst)
            del self.top[worst]

    def _drop_top(self, name: str) -> None:
        """Renamed aside before it is deleted, so a run killed meanwhile leaves no half-deleted
        policy under a name that counts."""
        gone = self.run_dir / TOP_DIR / (name + ".old")
        shutil.rmtree(gone, ignore_errors=True)
        (self.run_dir / TOP_DIR / name).rename(gone)
        shutil.rmtree(gone)

    def keep_if_best(self, carry, metrics: dict) -> None:
        """Export to ``policy-best/`` when this evaluation beats every earlier one of the run.

        Off-policy training moves the greedy policy between evaluations (the landing error can
        double from one to the next), so the latest policy is not the best one the run made.
        The new export is written beside the old one and swapped in, so a run killed mid-write
        keeps a complete ``policy-best/``."""
        score = eval_score(metrics)
        if score[0] == -math.inf or (self.best is not None and score <= self.best):
            return
        self._export_swapped(carry, self.run_dir / BEST_DIR, metrics)
        self.best = score
