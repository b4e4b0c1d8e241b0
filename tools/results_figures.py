"""Figures and tables of docs/results.md and docs/training.md, from what runs and eval.py wrote
(the docs have the commands that made the inputs).

    python tools/results_figures.py roll-energy --jca EVAL.json CSV --jca-star EVAL.json CSV \
        --walk EVAL.json --out docs/img
    python tools/results_figures.py curves LABEL=RUN_DIR ... --out docs/img/curve.png

roll-energy: ``EVAL.json`` is an ``eval.py --json`` file, ``CSV`` one trajectory of it
(``eval.py --csv``) drawn in the roll figure; writes ``results_roll.png`` and
``results_energy.png`` under --out and prints the markdown tables. curves: training return,
flip rate and evaluation landing error against env steps, one line per run.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from locust_mjx import analysis  # noqa: E402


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


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = top.add_subparsers(dest="command", required=True)
    c = sub.add_parser("curves", help="learning curves of runs")
    c.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    c.add_argument("--out", type=Path, required=True)
    c.set_defaults(func=curves)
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
