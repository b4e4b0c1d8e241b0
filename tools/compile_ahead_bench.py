"""Training without and with compiling ahead (``TrainConfig.compile_ahead``), side by side in
one run on one machine: each a fresh ``train.py`` process with an empty compilation cache of
its own, the two modes taking turns.

    python tools/compile_ahead_bench.py --preset fast --epochs 7 --eval-every 5    # a GPU
    python tools/compile_ahead_bench.py --preset smoke --epochs 3 --eval-every 2   # a CPU

For each process it prints, from its metrics log, the wall clock at the end of the first epoch
(the compiles before training), the hold-up at the first evaluation (the epoch after it, less a
steady epoch) and the wall clock at the last epoch, then the mean of each mode and the ratios
off / on.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from locust_mjx.run.config import PRESETS  # noqa: E402


def train_args(preset: str, epochs: int, eval_every: int) -> list[str]:
    cfg = PRESETS[preset][1]
    steps = cfg.loop.num_envs * (cfg.loop.prefill_steps + epochs * cfg.loop.steps_per_epoch)
    return [preset, "--total-env-steps", str(steps), "--eval-every", str(eval_every),
            "--checkpoint-every", "0", "--no-progress"]


def timings(metrics: Path, eval_every: int) -> dict:
    """From a run's metrics log: the first epoch's end, the first evaluation's hold-up, the
    last epoch's end (seconds of the run's wall clock)."""
    rows = [json.loads(line) for line in metrics.read_text().splitlines()]
    wall = [r["wall_s"] for r in rows]
    steps = [b - a for a, b in zip(wall, wall[1:], strict=False)]
    after_eval = eval_every  # index of the epoch that follows the first evaluation
    steady = sorted(d for i, d in enumerate(steps, start=1) if i != after_eval)
    hold = (steps[after_eval - 1] - steady[len(steady) // 2]
            if len(steps) >= after_eval and steady else float("nan"))
    return {"first_epoch_s": wall[0], "first_evaluation_hold_s": hold, "last_epoch_s": wall[-1]}


def run_one(args, ahead: bool, work: Path, k: int) -> dict:
    mode = "on" if ahead else "off"
    run_dir, cache = work / f"{mode}{k}", work / f"cache-{mode}{k}"
    env = {**os.environ, "LOCUST_MJX_JAX_CACHE": str(cache)}
    cmd = [sys.executable, str(ROOT / "train.py"), *train_args(args.preset, args.epochs, args.eval_every),
           "--run-dir", str(run_dir), "--compile-ahead", str(ahead)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"compile_ahead_bench: train.py failed ({' '.join(cmd)}):\n{proc.stderr[-3000:]}")
    out = {"mode": mode, "process_s": time.perf_counter() - t0,
           **timings(run_dir / "metrics.jsonl", args.eval_every)}
    print(f"compile ahead {mode:>3}: first epoch ends at {out['first_epoch_s']:6.1f} s, the first "
          f"evaluation holds training up {out['first_evaluation_hold_s']:5.1f} s, the last epoch "
          f"ends at {out['last_epoch_s']:6.1f} s ({out['process_s']:.1f} s the process)", flush=True)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="smoke", choices=sorted(PRESETS))
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--eval-every", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1, help="processes of each mode")
    parser.add_argument("--json", type=Path, help="also write the timings here")
    args = parser.parse_args(argv)
    if not 1 <= args.eval_every < args.epochs:
        parser.error(f"--eval-every {args.eval_every} must be at least 1 and below --epochs "
                     f"{args.epochs}, so that an epoch follows the first evaluation")
    if args.json is not None and args.json.exists():
        parser.error(f"--json {args.json} exists: give a new file")
    with tempfile.TemporaryDirectory(prefix="compile-ahead-") as tmp:
        runs = [run_one(args, ahead, Path(tmp), k)
                for k in range(args.repeats) for ahead in (False, True)]
    keys = ("first_epoch_s", "first_evaluation_hold_s", "last_epoch_s", "process_s")
    mean = {m: {key: sum(r[key] for r in runs if r["mode"] == m) / args.repeats for key in keys}
            for m in ("off", "on")}
    for key in keys:
        print(f"{key}: off {mean['off'][key]:.1f} s, on {mean['on'][key]:.1f} s, off / on "
              f"{mean['off'][key] / mean['on'][key]:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps({"args": vars(args) | {"json": str(args.json)},
                                         "runs": runs, "mean": mean}, indent=1) + "\n")


if __name__ == "__main__":
    main()
