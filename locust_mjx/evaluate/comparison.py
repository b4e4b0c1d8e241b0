"""A learner comparison's final table in CPU MuJoCo, and its flip study.

    python -m locust_mjx.evaluate.comparison CMP_DIR [--types over down up] \\
        [--distances 0.4 0.5 0.6 0.7] [--seeds 10] [--first-seed 10000] [--out DIR] [--overwrite]

CMP_DIR is what ``python -m locust_mjx.run.compare`` wrote: its ``summary.json`` names each
learner's runs. Every run's exported policy (``RUN/policy/``) is replayed on the grid from the
same fresh starts as eval.py replays it (the reporting noise and nominal physics), and its report
goes to ``RUN/eval/report_<first seed>.json`` in eval.py's format. Then, per learner, over its
seeds: rows at the target and the grid's mean landing error (mean and standard deviation over
seeds), the landings over 3 cm and the flips per 100 jumps (all its jumps pooled, with a 95%
Wilson interval), and the largest roll and pitch. Where ``compare --variants`` tried a learner
in several ways, each variant has its line, and the one with the lowest final in-training
landing error (never the reporting seeds) is marked picked. ``OUT/final.json`` and ``OUT/final.md`` hold
the table; ``OUT/flips.png`` the flips per 100 jumps and the median |roll| and |pitch| over the
episode (10-90% band) of each learner. OUT defaults to CMP_DIR; existing reports or outputs are
refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from locust_mjx import constants as C

FINAL_NAME = "final"
FLIPS_PLOT = "flips.png"
BAND = (10, 90)  # percentiles of the roll and pitch band


def load_summary(cmp_dir: Path) -> dict:
    """The comparison's ``summary.json`` (``python -m locust_mjx.run.compare``)."""
    path = Path(cmp_dir) / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: give the --out of a finished python -m "
                                "locust_mjx.run.compare")
    return json.loads(path.read_text())


def runs_of(cmp_dir: Path, summary: dict | None = None) -> dict[str, list[Path]]:
    """Learner -> its run directories, from the comparison's ``summary.json``: each
    ``CMP_DIR/<algo>/<run>``, wherever the comparison ran before it was moved here."""
    algos = (summary or load_summary(cmp_dir))["algos"]
    runs = {algo: [Path(cmp_dir) / algo / Path(r).name for r in s["runs"]]
            for algo, s in algos.items()}
    missing = [str(r) for dirs in runs.values() for r in dirs if not (r / "policy").is_dir()]
    if missing:
        raise FileNotFoundError(f"{missing[0]}/policy is missing: the comparison's runs must "
                                "have exported their policies")
    return runs


def picked_variants(summary: dict) -> dict[str, str]:
    """Learner -> its variant with the lowest final in-training landing error (mean over its
    seeds; the run's MJX evaluation on fresh starts, never the reporting seeds), for each
    learner that ``compare --variants`` tried in more than one way (``summary``: the
    comparison's ``summary.json``)."""
    groups: dict[str, list[str]] = {}
    for name in summary["algos"]:
        algo = summary.get("variants", {}).get(name, {}).get("algo", name)
        groups.setdefault(algo, []).append(name)
    return {algo: min(names, key=lambda n: summary["algos"][n]["final"]["landing_error_cm_mean"])
            for algo, names in groups.items() if len(names) > 1}


def run_row(rep: dict) -> dict:
    """One run's line: its rows at the target, grid mean, landings over 3 cm, flips, posture."""
    from locust_mjx.evaluate.analysis import meets_target

    eps = rep["episodes"]
    return {"rows_at_target": int(sum(meets_target(r) for r in rep["summary"])),
            "rows": len(rep["summary"]),
            "grid_mean_cm": float(np.mean([e["error_cm"] for e in eps])),
            "over_3cm": rep["landings_over"]["missed"], "jumps": len(eps),
            "flips": int(sum(bool(e["flipped"]) for e in eps)),
            "max_roll_deg": float(np.max([e["max_roll_deg"] for e in eps])),
            "max_pitch_deg": float(np.max([e["max_pitch_deg"] for e in eps]))}


def learner_row(runs: list[dict]) -> dict:
    """A learner's line from its runs' lines: spread over seeds, counts pooled over jumps."""
    from locust_mjx.evaluate.evaluation import wilson_interval

    jumps = sum(r["jumps"] for r in runs)
    flips, over = sum(r["flips"] for r in runs), sum(r["over_3cm"] for r in runs)
    out = {"seeds": len(runs), "rows": runs[0]["rows"], "jumps": jumps, "flips": flips, "over_3cm": over,
           "flips_per_100": 100 * flips / jumps,
           "flips_per_100_ci95": [100 * v for v in wilson_interval(flips, jumps)],
           "over_3cm_pct": 100 * over / jumps,
           "max_roll_deg": max(r["max_roll_deg"] for r in runs),
           "max_pitch_deg": max(r["max_pitch_deg"] for r in runs)}
    for key in ("rows_at_target", "grid_mean_cm"):
        values = np.array([r[key] for r in runs], float)
        out[f"{key}_mean"], out[f"{key}_std"] = float(values.mean()), float(values.std())
    return out


def posture_curves(episodes, control_dt: float) -> dict:
    """Median and 10-90% band of |roll| and |pitch| (degrees) at each control step, over the
    episodes that are still running at that step."""
    steps = max(len(e.trajectory["t"]) for e in episodes)
    out = {"t_s": [control_dt * (k + 1) for k in range(steps)]}
    for i, name in enumerate(("roll", "pitch")):
        table = np.full((len(episodes), steps), np.nan)
        for j, e in enumerate(episodes):
            angle = np.degrees(np.abs(e.trajectory["rpy"][:, i]))
            table[j, :angle.size] = angle
        lo, mid, hi = np.nanpercentile(table, [BAND[0], 50, BAND[1]], axis=0)
        out[name] = {"median": mid.tolist(), "low": lo.tolist(), "high": hi.tolist()}
    return out


def evaluate(cmp_dir: Path, types, distances, seeds: int, first_seed: int, out: Path,
             overwrite: bool = False) -> dict:
    from locust_mjx.evaluate.evaluation import (
        check_seeds,
        env_config_of,
        grid_tasks,
        report,
        run_grid,
    )
    from locust_mjx.learn.policy import Policy

    check_seeds(seeds, first_seed)
    summary = load_summary(cmp_dir)
    runs = runs_of(cmp_dir, summary)
    tasks = grid_tasks(types, distances, (0.06,), (0.06,))
    name = f"report_{first_seed}.json"
    outputs = [r / "eval" / name for dirs in runs.values() for r in dirs] + [
        out / f"{FINAL_NAME}.json", out / f"{FINAL_NAME}.md", out / FLIPS_PLOT]
    clash = [p for p in outputs if p.exists()]
    if clash and not overwrite:
        more = f" (and {len(clash) - 1} more)" if len(clash) > 1 else ""
        raise FileExistsError(f"{clash[0]} exists{more}: pass --overwrite to replace them")
    if not set(range(first_seed, first_seed + seeds)) <= set(C.REPORT_SEEDS):
        print(f"comparison: warning: seeds {first_seed}-{first_seed + seeds - 1} are not all "
              f"reporting seeds ({C.REPORT_SEEDS.start}-{C.REPORT_SEEDS.stop - 1})", file=sys.stderr)
    final = {"cmp_dir": str(cmp_dir), "types": list(types), "distances": list(distances),
             "seeds": seeds, "first_seed": first_seed, "jumps_per_seed": len(tasks) * seeds,
             "band": list(BAND), "picked": picked_variants(summary), "runs": {}, "learners": {},
             "posture": {}}
    for algo, dirs in runs.items():
        episodes = []
        for run_dir in dirs:
            policy = Policy(run_dir / "policy")
            env_cfg = env_config_of(policy)
            eps = run_grid(policy, tasks, seeds, env_cfg, first_seed=first_seed)
            rep = report(run_dir / "policy", env_cfg, eps)
            (run_dir / "eval").mkdir(exist_ok=True)
            (run_dir / "eval" / name).write_text(json.dumps(rep, indent=2))
            final["runs"].setdefault(algo, []).append({"run": str(run_dir), **run_row(rep)})
            episodes += eps
            print(f"comparison: {algo} {run_dir.name}: {final['runs'][algo][-1]}", flush=True)
        final["learners"][algo] = learner_row(final["runs"][algo])
        final["posture"][algo] = posture_curves(episodes, env_cfg.control_dt)
    import matplotlib.pyplot as plt

    from locust_mjx.evaluate.analysis import comparison_table_markdown, plot_flip_study

    out.mkdir(parents=True, exist_ok=True)
    (out / f"{FINAL_NAME}.json").write_text(json.dumps(final, indent=2))
    (out / f"{FINAL_NAME}.md").write_text(comparison_table_markdown(final))
    fig = plot_flip_study(final)
    fig.savefig(out / FLIPS_PLOT, dpi=110)
    plt.close(fig)
    return final


def main(argv: list[str] | None = None) -> int:
    from locust_mjx.core.runtime import configure_cpu_runtime

    configure_cpu_runtime()
    p = argparse.ArgumentParser(prog="python -m locust_mjx.evaluate.comparison",
                                description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cmp_dir", type=Path, help="the --out of python -m locust_mjx.run.compare")
    p.add_argument("--types", nargs="+", default=["over", "down", "up"])
    p.add_argument("--distances", nargs="+", type=float, default=[0.4, 0.5, 0.6, 0.7])
    p.add_argument("--seeds", type=int, default=10, help="starts per row (default 10)")
    p.add_argument("--first-seed", type=int, default=C.REPORT_SEEDS.start,
                   help=f"the first start's seed (default {C.REPORT_SEEDS.start})")
    p.add_argument("--out", type=Path, default=None, help="where the table and plot go "
                   "(default CMP_DIR)")
    p.add_argument("--overwrite", action="store_true", help="replace existing reports and outputs")
    args = p.parse_args(argv)
    from locust_mjx.learn.policy import PolicyError

    try:
        final = evaluate(args.cmp_dir, args.types, args.distances, args.seeds, args.first_seed,
                         args.out or args.cmp_dir, args.overwrite)
    except (FileExistsError, FileNotFoundError, PolicyError, ValueError) as err:
        print(f"comparison: {err}", file=sys.stderr)
        return 2
    from locust_mjx.evaluate.analysis import comparison_table_markdown

    print(comparison_table_markdown(final))
    return 0


if __name__ == "__main__":
    sys.exit(main())
