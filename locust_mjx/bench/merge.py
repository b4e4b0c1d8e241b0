"""Join benchmark JSON files that ran on one machine into one result, with the ratios recomputed.

A full run on a GPU can outlast a time-limited job, so its sections can run as separate
``python -m locust_mjx.bench --sections ...`` processes, one after another on the same machine.
This joins their files; it refuses files from different machines, where a ratio would compare
two cards.

    python -m locust_mjx.bench.merge sac.json brax.json --json bench.json
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

from locust_mjx.bench import report
from locust_mjx.core.cli_help import run_command

SAME_MACHINE_KEYS = ("device", "device_count", "cpu", "cores", "jax", "mujoco")


def read_result(path: Path) -> dict:
    """A benchmark file's result; a file that is not one is a ValueError naming it."""
    try:
        result = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not JSON ({err})") from err
    if not isinstance(result, dict) or not {"machine", "config"} <= set(result):
        raise ValueError(f"{path} is not a benchmark file (written by python -m locust_mjx.bench "
                         "--json): it has no 'machine' and 'config'")
    return result


def merge(results: list[dict]) -> dict:
    """One result from several runs' results; a section in two of them is an error."""
    if not results:
        raise ValueError("nothing to merge")
    machine = results[0]["machine"]
    merged: dict = {"machine": machine, "config": [r["config"] for r in results]}
    for i, result in enumerate(results):
        other = {k: result["machine"].get(k) for k in SAME_MACHINE_KEYS}
        if other != {k: machine.get(k) for k in SAME_MACHINE_KEYS}:
            raise ValueError(f"result {i} ran on another machine ({other}) than result 0 "
                             f"({machine}): its numbers cannot be put side by side")
        for key, value in result.items():
            if key in ("machine", "config", "compile", "ratios"):
                continue
            if key in merged:
                raise ValueError(f"section {key!r} is in more than one file")
            merged[key] = value
    merged["compile"] = report.compile_summary(merged)
    merged["ratios"] = report.ratios(merged)
    return merged


@dataclass
class MergeArgs:
    """Benchmark files of one machine to join."""

    files: tyro.conf.Positional[tuple[Path, ...]]
    """JSON files written by ``python -m locust_mjx.bench --json``"""
    json: Path | None = None
    """write the joined result here"""
    overwrite: bool = False
    """allow replacing an existing --json file"""


def main(args: MergeArgs) -> dict:


    missing = [str(f) for f in args.files if not Path(f).is_file()]
    if missing:
        raise FileNotFoundError(f"no such benchmark file(s): {missing}")
    if args.json is not None and args.json.exists() and not args.overwrite:
        raise FileExistsError(f"{args.json} exists: pass --overwrite to replace it")
    merged = merge([read_result(Path(f)) for f in args.files])
    report.print_report(merged)
    if args.json is not None:
        report.write_json(merged, args.json)
    return merged


def cli(args: MergeArgs) -> int:
    """The command: a file that is missing, not a benchmark's, or from another machine is one
    line on stderr and exit code 1."""
    try:
        main(args)
    except (OSError, ValueError, KeyError) as err:
        print(f"python -m locust_mjx.bench.merge: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(run_command(MergeArgs, cli))
