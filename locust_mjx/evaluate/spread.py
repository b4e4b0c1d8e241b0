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

    python -m locust_mjx.evaluate.spread --by-yaw REPORT.json [REPORT.json ...]

adds the landings over 3 cm (eval.py's per-landing bound) of all the reports together, by the
size of their start's yaw, and the rank correlation of a start's yaw with its misses.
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
from locust_mjx.evaluate import evaluation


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


def start_yaws(seeds, cfg=None, after_hold: bool = False) -> dict[int, float]:
    """Each seed's start yaw (rad), from the CPU twin's reset: the noise is drawn from the seed
    alone, so it is the same for every task. ``after_hold``: the yaw once ``cfg.hold_steps``
    control steps of the hold have passed, where the policy's first action comes (the start
    settling under the hold PD turns it too)."""
    import jax

    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.env.tasks import FixedTask

    twin = CpuLocustEnv(cfg)
    task = FixedTask("flat", 0.5).to_task()
    out = {}
    for seed in sorted(set(seeds)):
        twin.reset(jax.random.PRNGKey(seed), task)
        for _ in range(twin.cfg.hold_steps if after_hold else 0):
            twin.step(np.zeros(twin.model.nu))  # the hold PD drives the joints, not the action
        out[seed] = float(F.roll_pitch_yaw(twin.data.qpos[3:7].copy(), np)[2])
    return out


def report_env(report: dict):
    """The EnvConfig an eval.py report replayed in: its hold (reports written before they
    recorded the hold's target held toward home), start noise and physics."""
    from locust_mjx.core.serialize import from_json
    from locust_mjx.env.config import EnvConfig, InitNoise, PhysicsRanges

    return EnvConfig(hold_steps=report["hold_steps"], hold_target=report.get("hold_target", "home"),
                     noise=from_json(InitNoise, report["noise"]),
                     physics=from_json(PhysicsRanges, report["physics"]))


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


YAW_EDGES_DEG = (0.0, 1.0, 2.0, 3.0)
"""the bins of ``--by-yaw``: |start yaw| from each edge to the next, the last one open"""


@dataclasses.dataclass(frozen=True)
class YawBin:
    """The landings whose start's |yaw| lies in [``low_deg``, ``high_deg``)."""

    low_deg: float
    high_deg: float
    """inf for the last bin"""
    starts: int
    """distinct seeds"""
    landings: int
    missed: int
    """landings over 3 cm, flips and divergences (``evaluation.episode_missed``)"""
    rate_low: float
    rate_high: float
    """the Wilson 95% interval of missed / landings"""


def misses_by_yaw(episodes: list[dict], yaws: dict[int, float],
                  edges: tuple[float, ...] = YAW_EDGES_DEG) -> list[YawBin]:
    """``episodes`` (of any reports, pooled) binned by their start's |yaw| in degrees."""
    deg = np.array([abs(np.degrees(yaws[e["seed"]])) for e in episodes])
    missed = np.array([evaluation.episode_missed(e) for e in episodes])
    bins = []
    for low, high in zip(edges, (*edges[1:], np.inf), strict=True):
        inside = (deg >= low) & (deg < high)
        n, k = int(inside.sum()), int(missed[inside].sum())
        ci = evaluation.wilson_interval(k, n) if n else (float("nan"), float("nan"))
        bins.append(YawBin(low, float(high), len({e["seed"] for e, i in zip(episodes, inside,
                                                                           strict=True) if i}),
                           n, k, *ci))
    return bins


def yaw_rank_correlation(episodes: list[dict], yaws: dict[int, float]) -> tuple[float, float, int]:
    """Spearman's rho between a start's |yaw| and its misses (over every report and row), its
    p-value and the number of starts."""
    from scipy import stats

    seeds = sorted({e["seed"] for e in episodes})
    misses = dict.fromkeys(seeds, 0)
    for e in episodes:
        misses[e["seed"]] += evaluation.episode_missed(e)
    rho, p = stats.spearmanr([abs(yaws[s]) for s in seeds], [misses[s] for s in seeds])
    return float(rho), float(p), len(seeds)


def yaw_markdown(bins: list[YawBin]) -> str:
    lines = ["| start's yaw | starts | landings | over 3 cm | rate (95% interval) |",
             "|---|---|---|---|---|"]
    for b in bins:
        span = f"{b.low_deg:g}-{b.high_deg:g}°" if np.isfinite(b.high_deg) else f"{b.low_deg:g}° or more"
        rate = (f"{100 * b.missed / b.landings:.1f}% ({100 * b.rate_low:.1f}-{100 * b.rate_high:.1f}%)"
                if b.landings else "-")
        lines.append(f"| {span} | {b.starts} | {b.landings} | {b.missed} | {rate} |")
    return "\n".join(lines)


@dataclasses.dataclass
class SpreadConfig:
    reports: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """eval.py --json reports (every episode)"""
    rows: bool = False
    """also each report's per-row spread at the first touch-down and at rest"""
    by_yaw: bool = False
    """also the landings over 3 cm of all the reports together by the size of the start's yaw"""
    after_hold: bool = False
    """each start's yaw where the policy first acts, after the reports' hold (their hold, start
    noise and physics, which must agree), instead of at the reset"""


def run(cfg: SpreadConfig) -> int:
    loaded, envs = {}, {}
    for path in cfg.reports:
        try:
            report = json.loads(path.read_text())
            episodes = report["episodes"]
            if not episodes or "landing_y" not in episodes[0]:
                raise ValueError("no episodes with landing points")
            if cfg.after_hold and not {"hold_steps", "noise", "physics"} <= report.keys():
                print(f"spread: {path} does not record its hold, start noise and physics (an "
                      "older eval.py wrote it): replay it again for --after-hold", file=sys.stderr)
                return 2
            envs[str(path)] = report_env(report) if cfg.after_hold else None
        except (OSError, ValueError, KeyError, TypeError) as err:
            print(f"spread: {path} is not an eval.py --json report ({err})", file=sys.stderr)
            return 2
        loaded[str(path)] = episodes
    (first, env), *others = envs.items()
    for other, other_env in others:
        if other_env != env:
            print(f"spread: --after-hold needs reports replayed with one hold, start noise and "
                  f"physics; {first} and {other} differ", file=sys.stderr)
            return 2
    yaws = start_yaws({e["seed"] for eps in loaded.values() for e in eps}, env,
                      after_hold=cfg.after_hold)
    print(table_markdown({name: spread(eps, yaws) for name, eps in loaded.items()}))
    if cfg.rows:
        for name, eps in loaded.items():
            print(f"\n{name}: spread at the first touch-down and at rest, per row\n")
            print(rows_markdown(touchdown_to_rest(eps)))
    if cfg.by_yaw:
        pooled = [e for eps in loaded.values() for e in eps]
        rho, p, n = yaw_rank_correlation(pooled, yaws)
        print(f"\nlandings over 3 cm by the start's |yaw|, the {len(loaded)} reports together\n")
        print(yaw_markdown(misses_by_yaw(pooled, yaws)))
        print(f"\nSpearman's rho of a start's |yaw| with its misses over {n} starts: {rho:.2f} "
              f"(p = {p:.1g})")
    return 0


def main() -> None:
    sys.exit(run_command(SpreadConfig, run))


if __name__ == "__main__":
    main()
