"""Where a run's wall clock went, read from its metrics log (``metrics.jsonl``).

    python -m locust_mjx.run.timeline RUN_DIR [RUN_DIR ...]

For each run: its epochs and env steps, the wall clock at the end of the first epoch (the
compiles, the replay's prefill and one epoch), the steady epoch (the median epoch's length),
and the hold-ups: the seconds that the later epochs took beyond the steady one (in-training
evaluations, checkpoints, an evaluation's compile). ``--json`` writes the same numbers.

An epoch's row is logged before that epoch's evaluation, checkpoint and export, so the last
ones, after the last epoch (the final evaluation, the one checkpoint at the end of the ``fast``
preset, the export), are not in the log: the last epoch's end is not the run's. The hold-ups
also count the ordinary jitter of every epoch longer than the median (about 1 s a run on an
H100).
"""

from __future__ import annotations

import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from locust_mjx.core.cli_help import run_command


@dataclass
class TimelineConfig:
    runs: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """run directories, each with its metrics.jsonl"""
    json: Path | None = None
    """also write the rows here (an existing file is not replaced)"""


def timeline(metrics: list[dict]) -> dict:
    """The timing summary of one run's metrics rows (one per epoch, in order)."""
    if len(metrics) < 2:
        raise ValueError("a timeline needs at least two epochs in metrics.jsonl")
    wall = [row["wall_s"] for row in metrics]
    lengths = [b - a for a, b in zip(wall, wall[1:], strict=False)]
    steady = statistics.median(lengths)
    steps_per_epoch = metrics[-1]["env_steps"] - metrics[-2]["env_steps"]
    return {"epochs": len(metrics), "env_steps": metrics[-1]["env_steps"],
            "first_epoch_s": wall[0], "steady_epoch_s": steady,
            "steady_env_steps_per_s": steps_per_epoch / steady,
            "held_up_s": sum(d - steady for d in lengths if d > steady),
            "longest_epoch_s": max(lengths), "last_epoch_s": wall[-1]}


def read_run(run_dir: Path) -> dict:
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise ValueError(f"{run_dir} has no metrics.jsonl: pass a run directory")
    try:
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not one JSON object a line ({err})") from None
    try:
        return {"run": str(run_dir), **timeline(rows)}
    except KeyError as err:
        raise ValueError(f"{path}: an epoch's row has no {err} field") from None


COLUMNS = ("run", "epochs", "env steps", "first epoch ends", "steady epoch",
           "steady env steps/s", "held up", "longest epoch", "last epoch ends")


def table(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append(f"| {r['run']} | {r['epochs']} | {r['env_steps'] / 1e6:.1f} M | "
                     f"{r['first_epoch_s']:.1f} s | {r['steady_epoch_s']:.2f} s | "
                     f"{r['steady_env_steps_per_s']:,.0f} | {r['held_up_s']:.1f} s | "
                     f"{r['longest_epoch_s']:.1f} s | {r['last_epoch_s']:.1f} s |")
    return "\n".join(lines)


def run(cfg: TimelineConfig) -> int:
    if cfg.json is not None and cfg.json.exists():
        print(f"timeline: {cfg.json} exists; choose another --json path", file=sys.stderr)
        return 2
    try:
        rows = [read_run(d) for d in cfg.runs]
    except ValueError as err:
        print(f"timeline: {err}", file=sys.stderr)
        return 2
    print(table(rows))
    if cfg.json is not None:
        cfg.json.parent.mkdir(parents=True, exist_ok=True)
        cfg.json.write_text(json.dumps(rows, indent=1))
    return 0


def main() -> None:
    sys.exit(run_command(TimelineConfig, run))


if __name__ == "__main__":
    main()
