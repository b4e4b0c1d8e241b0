"""Figures and tables of docs/results.md and docs/training.md, from what runs and eval.py wrote
(the docs have the commands that made the inputs).

    python tools/results_figures.py roll-energy --jca EVAL.json CSV --jca-star EVAL.json CSV \
        --walk EVAL.json --out docs/img
    python tools/results_figures.py curves LABEL=RUN_DIR ... --out docs/img/curve.png
    python tools/results_figures.py compare-extras COMPARE_OUT
    python tools/results_figures.py eval-table EVAL.json ...
    python tools/results_figures.py reach-table REACH.json ...

roll-energy: ``EVAL.json`` is an ``eval.py --json`` file, ``CSV`` one trajectory of it
(``eval.py --csv``) drawn in the roll figure; writes ``results_roll.png`` and
``results_energy.png`` under --out and prints the markdown tables. curves: training return,
flip rate and evaluation landing error against env steps, one line per run. compare-extras:
the columns of docs/results.md's comparison table that compare's own table.md lacks (best mean
landing error on the way, final evaluation flips over seeds, last training flip rate per seed).
eval-table: the accuracy table of eval.py files (README, docs/results.md), one row per task, with
whether the row is at the target, then the rows at the target and the mean landing error over the
rows. miss-table: each row's miss split along x and across, mean and sd, one block of columns per
LABEL=EVAL.json.
"""

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from locust_mjx.evaluate import analysis  # noqa: E402
from locust_mjx.evaluate.comparison import runs_of  # noqa: E402


def markdown(rows: list[dict]) -> str:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join(f"{v:.3g}" if isinstance(v, float) else str(v)
                                       for v in r.values()) + " |")
    return "\n".join(lines)


CURVE_KEYS = ("episode/return", "episode/flipped", "eval/landing_error_cm")


def curves(args) -> None:
    runs = dict(item.split("=", 1) for item in args.runs)
    fig = analysis.plot_learning_curves(runs, keys=CURVE_KEYS)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110, bbox_inches="tight")
    print("wrote", args.out)


def compare_extras(args) -> None:
    summary = json.loads((args.out_dir / "summary.json").read_text())
    print("| algo | best mean landing error (cm, at env steps) | final eval flips | last training "
          "flip rate per seed |\n|---|---|---|---|")
    for algo, s in summary["algos"].items():
        curve = s["vs_env_steps"]
        best = min((e, x) for e, x in zip(curve["landing_error_cm"]["mean"], curve["env_steps"],
                                          strict=True) if e is not None)
        flips, rates = 0, []
        for run in runs_of(args.out_dir)[algo]:
            rows = analysis.load_metrics(run)
            flips += int(rows["eval/flips"][~np.isnan(rows["eval/flips"])][-1])
            trained = rows.get("episode/flipped", np.array([np.nan]))
            trained = trained[~np.isnan(trained)]
            rates.append(f"{trained[-1]:.2f}" if trained.size else "-")
        print(f"| {algo} | {best[0]:.1f} ({best[1]:.0f}) | {flips} | {' '.join(rates)} |")


def eval_table(args) -> None:
    summary = [row for path in args.evals for row in analysis.load_eval(path)["summary"]]
    print(analysis.accuracy_table_markdown(summary))
    at = sum(analysis.meets_target(r) for r in summary)
    mean = np.mean([r["mean_error_cm"] for r in summary])  # every row has the same episodes
    print(f"\n{at} of {len(summary)} rows at the target, {mean:.2f} cm mean landing error "
          "over the rows")


def episode_shift(args) -> None:
    shift = analysis.episode_shift(analysis.load_eval(args.a), analysis.load_eval(args.b))
    print(json.dumps(shift, indent=1))


def miss_table(args) -> None:
    summaries = {}
    for item in args.evals:
        label, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"miss-table: {item!r} is not LABEL=EVAL_JSON")
        summaries[label] = analysis.load_eval(Path(path))["summary"]
    try:
        print(analysis.miss_components_markdown(summaries))
    except ValueError as err:
        raise SystemExit(f"miss-table: {err}") from err


def reach_table(args) -> None:
    from locust_mjx.evaluate import reach

    try:
        print(reach.table_markdown({path.stem: json.loads(path.read_text()) for path in args.files}))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SystemExit(f"reach-table: not a reach search's JSON ({type(err).__name__}: {err})") from None


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = top.add_subparsers(dest="command", required=True)
    c = sub.add_parser("curves", help="learning curves of runs")
    c.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    c.add_argument("--out", type=Path, required=True)
    c.set_defaults(func=curves)
    e = sub.add_parser("compare-extras", help="more columns for a compare output directory")
    e.add_argument("out_dir", type=Path, metavar="COMPARE_OUT")
    e.set_defaults(func=compare_extras)
    t = sub.add_parser("eval-table", help="accuracy table of eval.py --json files")
    t.add_argument("evals", nargs="+", type=Path, metavar="EVAL_JSON")
    t.set_defaults(func=eval_table)
    m = sub.add_parser("miss-table", help="the landing miss split along x and across it")
    m.add_argument("evals", nargs="+", metavar="LABEL=EVAL_JSON")
    m.set_defaults(func=miss_table)
    s = sub.add_parser("episode-shift", help="how two evaluations of the same episodes differ")
    s.add_argument("a", type=Path, metavar="EVAL_JSON")
    s.add_argument("b", type=Path, metavar="OTHER_EVAL_JSON")
    s.set_defaults(func=episode_shift)
    r = sub.add_parser("reach-table", help="the searches of python -m locust_mjx.evaluate.reach")
    r.add_argument("files", nargs="+", type=Path, metavar="REACH_JSON")
    r.set_defaults(func=reach_table)
    p = sub.add_parser("roll-energy", help="JCA vs JCA* roll, walking vs jumping energy")
    p.set_defaults(func=roll_energy)
    p.add_argument("--jca", nargs=2, type=Path, required=True, metavar=("EVAL_JSON", "CSV"))
    p.add_argument("--jca-star", nargs=2, type=Path, required=True, metavar=("EVAL_JSON", "CSV"))
    p.add_argument("--walk", type=Path, required=True, metavar="EVAL_JSON")
    p.add_argument("--out", type=Path, required=True)
    args = top.parse_args()
    args.func(args)


def roll_energy(args) -> None:
    args.out.mkdir(parents=True, exist_ok=True)
    evals = {"JCA": analysis.load_eval(args.jca[0]),
             "JCA*": analysis.load_eval(args.jca_star[0])}
    fig = analysis.plot_roll({"JCA": args.jca[1], "JCA*": args.jca_star[1]})
    fig.savefig(args.out / "results_roll.png", dpi=110, bbox_inches="tight")
    print(markdown(analysis.posture_table(evals)) + "\n")
    rows = analysis.energy_table({"jump (JCA)": evals["JCA"],
                                  "walk": analysis.load_eval(args.walk)})
    analysis.plot_energy(rows).savefig(args.out / "results_energy.png", dpi=110,
                                       bbox_inches="tight")
    print(markdown(rows) + "\n")
    print(analysis.energy_saving_text(rows[0], rows[1]))


if __name__ == "__main__":
    main()
