"""Compare learners: every algorithm x seed of one preset, then a JSON summary and a plot.

    python -m locust_mjx.run.compare --preset smoke --algos sac jca-star ddpg a2c ppo --seeds 3 \\
        --out results/compare_smoke [--overwrite | --resume] [-- TRAIN.PY OPTIONS]

Options after ``--`` override the preset as on ``train.py`` (for example ``-- --total-env-steps
2000``). Runs go to ``OUT/<algo>/seed<k>/`` (ordinary run directories); ``OUT/summary.json``
holds, per algorithm, the deterministic evaluation's return and landing error against env steps
and against wall-clock seconds (mean, standard deviation and count over seeds) and at the end;
``OUT/comparison.png`` plots them; ``OUT/table.md`` tabulates the final values. Evaluation runs
every ``--eval-every`` epochs (default 1) so that every algorithm has a curve; PPO evaluates at
its ``ppo.num_evals`` points.

``--resume`` continues a comparison that was stopped (a time limit, a killed job): finished runs
are kept, a stopped run continues from its latest checkpoint (``train.py --resume``), missing
runs start. Give it the same options as the first call; ``--time-limit-min`` after ``--`` then
bounds each run of this call, which is how a long comparison fits into short jobs. A PPO run
cannot resume: it is kept when it exported its policy, and otherwise named in an error.

``--budget-min B`` compares at equal wall clock instead: each learner gets B minutes for all its
seeds. A learner that can sweep trains them side by side in one program (``train.py --sweep
seed=0,1,...``, run directories ``OUT/<algo>/NN-seed=k/``), the others one after another, B / N
minutes each (``OUT/<algo>/seed<k>/``): either way a seed has about B / N minutes of the device,
compiles included. A run that has used its time is finished; ``--resume`` gives a stopped one
what is left of it.

``--variants FILE`` tunes every learner alike: FILE maps each learner to a list of settings to
try, the same number for every learner (``{"sac": [{}, {"sac.actor_lr": 3e-4}], "ppo": [{},
{"ppo.learning_rate": 1e-4}], ...}``, settings as ``train.py --sweep`` takes them). Each
variant is a learner of the comparison of its own, with its seeds and its budget: the one with
no settings keeps the learner's name (``OUT/sac/``), the others are ``OUT/sac@1/``, ...
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np

from locust_mjx.constants import METRICS_NAME

CURVE_POINTS = 25
METRICS = {"return": "eval/return", "landing_error_cm": "eval/landing_error_cm"}


def last_row(run_dir: Path) -> dict | None:
    path = Path(run_dir) / METRICS_NAME
    lines = path.read_text().splitlines() if path.is_file() else []
    return json.loads(lines[-1]) if lines else None


def finished(run_dir: Path, total_env_steps: int, limit_s: float | None = None) -> bool:
    """Whether a run exported its policy after logging ``total_env_steps`` or more, or (with
    ``limit_s``) after training that many wall-clock seconds."""
    row = last_row(run_dir)
    if not (Path(run_dir) / "policy").is_dir() or row is None:
        return False
    return row["env_steps"] >= total_env_steps or (
        limit_s is not None and row.get("wall_s", 0.0) >= limit_s)


def used_s(run_dir: Path) -> float:
    """The wall-clock seconds a run has logged (0 for one that has logged nothing)."""
    row = last_row(run_dir)
    return float(row.get("wall_s", 0.0)) if row else 0.0


def on_grid(xs: list[np.ndarray], ys: list[np.ndarray], grid: np.ndarray) -> dict:
    """Mean, standard deviation and count over runs of each run's curve interpolated onto
    ``grid``; a run counts only inside the range it covers (no extrapolation)."""
    table = np.full((len(xs), grid.size), np.nan)
    for i, (x, y) in enumerate(zip(xs, ys, strict=True)):
        inside = (grid >= x[0]) & (grid <= x[-1])
        table[i, inside] = np.interp(grid[inside], x, y)
    count = np.sum(np.isfinite(table), axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a column no run covers is NaN
        mean, std = np.nanmean(table, axis=0), np.nanstd(table, axis=0)
    return {"mean": _list(mean), "std": _list(std), "n": count.tolist()}


def _list(a: np.ndarray) -> list:
    return [None if not np.isfinite(v) else float(v) for v in a]  # JSON has no NaN


def summarize_algo(run_dirs: list[Path]) -> dict:
    from locust_mjx.run.layout import eval_rows  # imports jax: after main's CPU runtime flags

    rows = [eval_rows(d) for d in run_dirs]
    if any(not r for r in rows):
        empty = [str(d) for d, r in zip(run_dirs, rows, strict=True) if not r]
        raise ValueError(f"no evaluation rows in {empty}: was eval_every 0?")
    out: dict = {"runs": [str(d) for d in run_dirs]}
    for axis in ("env_steps", "wall_s"):
        xs = [np.array([row[axis] for row in r], float) for r in rows]
        grid = np.unique(np.concatenate(xs)) if axis == "env_steps" else np.linspace(
            min(x[0] for x in xs), max(x[-1] for x in xs), CURVE_POINTS)
        if grid.size > CURVE_POINTS:
            grid = np.linspace(grid[0], grid[-1], CURVE_POINTS)
        curves = {axis: grid.tolist()}
        for name, key in METRICS.items():
            curves[name] = on_grid(xs, [np.array([row[key] for row in r], float) for r in rows],
                                   grid)
        out[f"vs_{axis}"] = curves
    final = {name: np.array([r[-1][key] for r in rows]) for name, key in METRICS.items()}
    out["final"] = {**{f"{name}_{stat}": float(fn(v)) for name, v in final.items()
                       for stat, fn in (("mean", np.mean), ("std", np.std))},
                    "env_steps": float(np.mean([r[-1]["env_steps"] for r in rows])),
                    "wall_s_mean": float(np.mean([r[-1]["wall_s"] for r in rows])),
                    "seeds": len(rows)}
    return out


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex="col")
    for algo, s in summary["algos"].items():
        for col, axis in enumerate(("env_steps", "wall_s")):
            curves = s[f"vs_{axis}"]
            x = np.array(curves[axis])
            for row, name in enumerate(METRICS):
                mean = np.array([np.nan if v is None else v for v in curves[name]["mean"]])
                std = np.array([np.nan if v is None else v for v in curves[name]["std"]])
                ax = axes[row, col]
                (line,) = ax.plot(x, mean, label=algo if row == col == 0 else None)
                ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    for col, label in enumerate(("env steps", "wall-clock (s)")):
        axes[1, col].set_xlabel(label)
    for row, label in enumerate(("eval return", "eval landing error (cm)")):
        axes[row, 0].set_ylabel(label)
    axes[0, 0].legend()
    seeds = {s["final"]["seeds"] for s in summary["algos"].values()}
    fig.suptitle(f"preset {summary['preset']}: mean +- std over {'/'.join(map(str, sorted(seeds)))} "
                 "seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(summary: dict) -> str:
    lines = ["| algo | seeds | env steps | wall (s) | eval return | landing error (cm) |",
             "|---|---|---|---|---|---|"]
    for algo, s in summary["algos"].items():
        f = s["final"]
        lines.append(f"| {algo} | {f['seeds']} | {f['env_steps']:.0f} | {f['wall_s_mean']:.0f} | "
                     f"{f['return_mean']:.2f} +- {f['return_std']:.2f} | "
                     f"{f['landing_error_cm_mean']:.1f} +- {f['landing_error_cm_std']:.1f} |")
    return "\n".join(lines) + "\n"


def together(cfg) -> bool:
    """Whether ``cfg``'s seeds can train side by side in one program (a sweep)."""
    from locust_mjx.env.config import CPU_IMPL
    from locust_mjx.learn.learners import learner
    from locust_mjx.run.algos import resolve_impl

    return learner(cfg.algo).sweep and resolve_impl(cfg).env.impl != CPU_IMPL


def remaining_min(limit_s: float | None, used: float) -> float | None:
    return None if limit_s is None else max(limit_s - used, 0.0) / 60


def train_one(cfg, limit_s: float | None, preset: str, name: str) -> None:
    """Start, keep or continue one run (``limit_s``: the wall clock it may train in all)."""
    from locust_mjx.constants import CONFIG_NAME
    from locust_mjx.learn.learners import learner
    from locust_mjx.run.algos import make_run

    run_dir = cfg.run_dir
    if limit_s is not None:
        cfg = dataclasses.replace(cfg, time_limit_min=remaining_min(limit_s, used_s(run_dir)))
    if not (run_dir / CONFIG_NAME).is_file():
        print(f"compare: {name} -> {run_dir}", flush=True)
        make_run(cfg, preset).train()
    elif finished(run_dir, cfg.total_env_steps, limit_s):
        print(f"compare: {name}: finished, kept", flush=True)
    elif not learner(cfg.algo).resume:
        raise FileExistsError(f"{run_dir}: a {cfg.algo} run that stopped before it ended "
                              "cannot resume; delete it to run it again")
    else:
        print(f"compare: {name}: resuming {run_dir}", flush=True)
        make_run(dataclasses.replace(cfg, resume=run_dir), preset).train()


def train_together(cfg, seeds: int, root: Path, budget_min: float, preset: str) -> list[Path]:
    """Seeds 0 .. ``seeds`` - 1 of ``cfg`` as one sweep in ``root``, ``budget_min`` minutes of
    wall clock for all of them (what is left of it when the sweep resumes); their run dirs."""
    from locust_mjx.run.sweep import SWEEP_NAME, Sweep

    limit_s = 60 * budget_min
    if not (root / SWEEP_NAME).is_file():
        print(f"compare: {cfg.algo} seeds 0-{seeds - 1}, side by side -> {root}", flush=True)
        sweep = Sweep(dataclasses.replace(cfg, run_dir=root, time_limit_min=budget_min,
                                          sweep=("seed=" + ",".join(map(str, range(seeds))),)),
                      preset)
        sweep.train()
        return [run.run_dir for run in sweep.runs]
    dirs = [root / name for name in json.loads((root / SWEEP_NAME).read_text())["variants"]]
    if len(dirs) != seeds:
        raise ValueError(f"{root} holds a sweep of {len(dirs)} seeds, not --seeds {seeds}: give "
                         "the first call's options, or another --out")
    if all(finished(d, cfg.total_env_steps, limit_s) for d in dirs):
        print(f"compare: {cfg.algo}: finished, kept", flush=True)
        return dirs
    left = remaining_min(limit_s, max(used_s(d) for d in dirs))
    print(f"compare: {cfg.algo}: resuming {root} for {left:.2f} min", flush=True)
    Sweep(dataclasses.replace(cfg, resume=root, time_limit_min=left), preset).train()
    return dirs


def parse_variants(path: Path | None, algos: list[str]) -> dict[str, tuple[str, dict]]:
    """Entry name -> (learner, its settings): one per learner without ``path``, else every
    variant the file lists, the same number for each learner of ``algos``."""
    if path is None:
        return {algo: (algo, {}) for algo in algos}
    try:
        listed = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"--variants {path}: not a readable JSON file ({err})") from None
    if not isinstance(listed, dict) or any(
            not isinstance(v, list) or not all(isinstance(o, dict) for o in v)
            for v in listed.values()):
        raise ValueError(f"--variants {path}: expected {{learner: [{{setting: value}}, ...]}}")
    missing = [a for a in algos if a not in listed]
    counts = {a: len(listed[a]) for a in algos if a in listed}
    if missing or len(set(counts.values())) > 1 or 0 in counts.values():
        raise ValueError(f"--variants {path}: every learner needs the same number of variants "
                         f"(got {counts}{f', none for {missing}' if missing else ''})")
    out = {}
    for algo in algos:
        if sum(not o for o in listed[algo]) > 1:
            raise ValueError(f"--variants {path}: {algo} lists its default settings twice")
        for k, overrides in enumerate(listed[algo]):
            out[algo if not overrides else f"{algo}@{k}"] = (algo, overrides)
    return out


def parse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    own, overrides = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (
        argv, [])
    p = argparse.ArgumentParser(prog="python -m locust_mjx.run.compare", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="smoke", help="train.py preset (default smoke)")
    p.add_argument("--algos", nargs="+", default=None,
                   help="learners to compare (default: every registered one)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 per algorithm")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    mode.add_argument("--resume", action="store_true",
                      help="keep the finished runs in --out, continue the stopped ones")
    p.add_argument("--eval-every", type=int, default=1, help="epochs between evaluations")
    p.add_argument("--variants", type=Path, default=None,
                   help="JSON: each learner's settings to try, the same number for each")
    p.add_argument("--budget-min", type=float, default=None,
                   help="each learner's wall-clock minutes for all its seeds (seeds side by side "
                        "in one program where the learner can sweep, else B / N each)")
    return p.parse_args(own), overrides


def main(argv: list[str] | None = None) -> Path:
    from locust_mjx.core.runtime import configure_cpu_runtime

    configure_cpu_runtime()
    import tyro

    from locust_mjx.learn.learners import names
    from locust_mjx.run.config import PRESETS

    args, overrides = parse(sys.argv[1:] if argv is None else argv)
    args.algos = args.algos or list(names())
    unknown = [a for a in args.algos if a not in names()]
    if unknown or args.preset not in PRESETS or args.seeds < 1:
        raise SystemExit(f"compare: unknown algos {unknown} (choose from {list(names())}), preset "
                         f"{args.preset!r} (choose from {list(PRESETS)}) or --seeds {args.seeds}")
    if args.budget_min is not None and not args.budget_min > 0:
        raise SystemExit(f"compare: --budget-min {args.budget_min}: give a positive number of "
                         "minutes")
    base = tyro.extras.overridable_config_cli(PRESETS, args=[args.preset, *overrides])
    variants = parse_variants(args.variants, args.algos)
    from locust_mjx.run.sweep import apply

    # every variant's config, each setting checked, before anything is made
    cfgs = {name: apply(dataclasses.replace(base, algo=algo, eval_every=args.eval_every,
                                            progress=False, overwrite=False, resume=None),
                        settings) for name, (algo, settings) in variants.items()}
    out = args.out
    if out.exists() and any(out.iterdir()) and not args.resume:
        if not args.overwrite:
            raise FileExistsError(f"{out} exists and is not empty: pass --overwrite to replace it "
                                  "or --resume to continue it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, list[Path]] = {}
    for name, cfg in cfgs.items():
        if args.budget_min is not None and together(cfg):
            runs[name] = train_together(cfg, args.seeds, out / name, args.budget_min, args.preset)
            continue
        limit_s = None if args.budget_min is None else 60 * args.budget_min / args.seeds
        for seed in range(args.seeds):
            run_dir = out / name / f"seed{seed}"
            runs.setdefault(name, []).append(run_dir)
            train_one(dataclasses.replace(cfg, seed=seed, run_dir=run_dir), limit_s, args.preset,
                      f"{name} seed {seed}")
    summary = {"preset": args.preset, "overrides": overrides, "seeds": args.seeds,
               "eval_every": args.eval_every, "budget_min": args.budget_min,
               "variants": {name: {"algo": algo, "settings": settings}
                            for name, (algo, settings) in variants.items()},
               "metrics": {name: key for name, key in METRICS.items()},
               "algos": {algo: summarize_algo(dirs) for algo, dirs in runs.items()}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "table.md").write_text(table(summary))
    plot(summary, out / "comparison.png")
    print(table(summary) + f"compare: {out / 'summary.json'}, {out / 'comparison.png'}")
    return out


if __name__ == "__main__":
    try:
        main()
    except (FileExistsError, FileNotFoundError, ValueError) as err:
        # a directory in the way or a setting that does not fit, found before or between runs
        raise SystemExit(f"compare: {err}") from None
