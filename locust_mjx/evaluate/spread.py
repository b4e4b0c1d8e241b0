"""Where a policy's landings scatter, and how much of it the start's yaw explains.

    python -m locust_mjx.evaluate.spread REPORT.json [REPORT.json ...]

reads eval.py's ``--json`` reports (every episode) and, per report, splits each landing's miss
into along (x) and across (y) the jump, centred per row so that a row's bias (which an aim
correction takes out) is not counted as spread. The across miss is then fitted as
``k x (start yaw x distance)``: a policy that ignores its start's yaw lands that far to the
side (``k`` = 1), one that corrects it fully does not (``k`` = 0). Each start's yaw is read from
the CPU twin's reset of its seed, the start every eval.py episode begins from.

    python -m locust_mjx.evaluate.spread --rows REPORT.json [REPORT.json ...]

adds, per report and row, the same spread at the first touch-down and at rest: how much of
the flight's miss the landing takes out.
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
from locust_mjx.env import features as F


@dataclasses.dataclass(frozen=True)
class Spread:
    episodes: int
    along_sd_cm: float
    """standard deviation of the along-x miss about each row's mean"""
    across_sd_cm: float
    """the same across (y)"""
    yaw_gain: float
    """k of ``across = k x yaw x distance``, least squares through 0 (1: the yaw uncorrected)"""
    yaw_corr: float
    """correlation of the across miss with yaw x distance"""
    across_sd_without_yaw_cm: float
    """the across spread left once ``k x yaw x distance`` is taken out"""


def start_yaws(seeds, cfg=None) -> dict[int, float]:
    """Each seed's start yaw (rad), from the CPU twin's reset: the noise is drawn from the seed
    alone, so it is the same for every task."""
    import jax

    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.env.tasks import FixedTask

    twin = CpuLocustEnv(cfg)
    task = FixedTask("flat", 0.5).to_task()
    out = {}
    for seed in sorted(set(seeds)):
        twin.reset(jax.random.PRNGKey(seed), task)
        out[seed] = float(F.roll_pitch_yaw(twin.data.qpos[3:7].copy(), np)[2])
    return out


def by_row(episodes: list[dict]) -> dict[tuple, list[dict]]:
    """The episodes grouped by row, in the order of first appearance: a row is a task, every
    field of it, as evaluation.summarize groups."""
    rows: dict[tuple, list[dict]] = {}
    for ep in episodes:
        rows.setdefault(tuple(sorted(ep["task"].items())), []).append(ep)
    return rows


def centred_misses(episodes: list[dict], yaws: dict[int, float]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
    """(along, across) misses in cm and the yaw's lever (start yaw x distance, in cm), each
    minus its row's mean, and the episodes in that order. The lever is
    centred as the across miss is: a row's bias is taken out of the miss, and the share of it
    that its starts' mean yaw explains with it."""
    along, across, levers, order = [], [], [], []
    for eps in by_row(episodes).values():
        dx = np.array([100 * (e["landing_x"] - e["target_x"]) for e in eps])
        dy = np.array([100 * (e["landing_y"] - e["target_y"]) for e in eps])
        lever = np.array([100 * yaws[e["seed"]] * e["task"]["distance"] for e in eps])
        along.extend(dx - dx.mean())
        across.extend(dy - dy.mean())
        levers.extend(lever - lever.mean())
        order.extend(eps)
    return np.array(along), np.array(across), np.array(levers), order


def spread(episodes: list[dict], yaws: dict[int, float]) -> Spread:
    along, across, lever, order = centred_misses(episodes, yaws)
    gain = float(lever @ across / (lever @ lever)) if lever.any() else 0.0
    corr = float(np.corrcoef(lever, across)[0, 1]) if lever.std() > 0 and across.std() > 0 else 0.0
    return Spread(len(order), float(along.std()), float(across.std()), gain, corr,
                  float((across - gain * lever).std()))


@dataclasses.dataclass(frozen=True)
class RowSettle:
    """One row's spread at the first touch-down after the flight and at rest (each about the
    row's mean), over its episodes that touched down."""

    row: str
    episodes: int
    touchdown_along_sd_cm: float
    rest_along_sd_cm: float
    touchdown_across_sd_cm: float
    rest_across_sd_cm: float


def touchdown_to_rest(episodes: list[dict]) -> list[RowSettle]:
    """Per row (in the order of first appearance), the along and across spread at touch-down
    (``touchdown_x``/``_y``) and at rest (``landing_x``/``_y``). An episode without a touch-down
    (NaN or missing) is left out of both, so the two compare the same jumps."""
    def touched(ep):
        x, y = ep.get("touchdown_x"), ep.get("touchdown_y")
        return x is not None and y is not None and np.isfinite(x) and np.isfinite(y)

    def sd(eps, key, ref):
        return float(np.std([100 * (e[key] - e[ref]) for e in eps]))

    return [RowSettle(f"{eps[0]['task']['kind']} {100 * eps[0]['task']['distance']:.0f} cm",
                      len(eps), sd(eps, "touchdown_x", "target_x"), sd(eps, "landing_x", "target_x"),
                      sd(eps, "touchdown_y", "target_y"), sd(eps, "landing_y", "target_y"))
            for eps in by_row([ep for ep in episodes if touched(ep)]).values()]


def rows_markdown(rows: list[RowSettle]) -> str:
    lines = ["| row | episodes | along sd, touch-down | along sd, at rest | across sd, touch-down "
             "| across sd, at rest |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.row} | {r.episodes} | {r.touchdown_along_sd_cm:.2f} cm "
                     f"| {r.rest_along_sd_cm:.2f} cm | {r.touchdown_across_sd_cm:.2f} cm "
                     f"| {r.rest_across_sd_cm:.2f} cm |")
    return "\n".join(lines)


def table_markdown(named: dict[str, Spread]) -> str:
    lines = ["| report | episodes | along sd | across sd | across = k x yaw x distance: k | "
             "correlation | across sd without it |", "|---|---|---|---|---|---|---|"]
    for name, s in named.items():
        lines.append(f"| {name} | {s.episodes} | {s.along_sd_cm:.2f} cm | {s.across_sd_cm:.2f} cm "
                     f"| {s.yaw_gain:.2f} | {s.yaw_corr:.2f} | {s.across_sd_without_yaw_cm:.2f} cm |")
    return "\n".join(lines)


@dataclasses.dataclass
class SpreadConfig:
    reports: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """eval.py --json reports (every episode)"""
    rows: bool = False
    """also each report's per-row spread at the first touch-down and at rest"""


def run(cfg: SpreadConfig) -> int:
    loaded = {}
    for path in cfg.reports:
        try:
            episodes = json.loads(path.read_text())["episodes"]
            if not episodes or "landing_y" not in episodes[0]:
                raise ValueError("no episodes with landing points")
        except (OSError, ValueError, KeyError, TypeError) as err:
            print(f"spread: {path} is not an eval.py --json report ({err})", file=sys.stderr)
            return 2
        loaded[str(path)] = episodes
    yaws = start_yaws({e["seed"] for eps in loaded.values() for e in eps})
    print(table_markdown({name: spread(eps, yaws) for name, eps in loaded.items()}))
    if cfg.rows:
        for name, eps in loaded.items():
            print(f"\n{name}: spread at the first touch-down and at rest, per row\n")
            print(rows_markdown(touchdown_to_rest(eps)))
    return 0


def main() -> None:
    sys.exit(run_command(SpreadConfig, run))


if __name__ == "__main__":
    main()
