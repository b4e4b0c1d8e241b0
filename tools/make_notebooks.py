"""Write the analysis notebooks (outputs empty) from the cell sources below.

Run after editing: ``python tools/make_notebooks.py``. Each notebook's first code cell is tagged
``parameters`` (papermill) and defaults to the results shipped in ``results/``.
"""

from __future__ import annotations

from pathlib import Path

import nbformat

OUT = Path(__file__).resolve().parents[1] / "notebooks"

COMMON = """%matplotlib inline
from pathlib import Path
from locust_mjx.evaluate import analysis"""

NOTEBOOKS = {
    "training": ("# Training curves\n\nLearning curves of one or more runs (their `metrics.jsonl`)."
                 " Give several run directories to compare algorithms.",
                 """run_dirs = {"JCA (smoke)": "../results/smoke/run"}""", [
        """fig = analysis.plot_learning_curves(run_dirs, keys=("episode/return", "episode/distance"))""",
        """fig = analysis.plot_learning_curves(run_dirs, keys=("loss/q", "alpha", "env_steps_per_s"))""",
        """m = analysis.load_metrics(next(iter(run_dirs.values())))
{k: float(v[-1]) for k, v in m.items() if k.startswith("eval/")}""",
    ]),
    "jumps": ("# Jumps\n\nTrajectories, take-off torques, landing errors and roll from an `eval.py` "
              "output directory (`--json eval.json --csv csv`).", """eval_dir = "../results/smoke/eval"
roll_csvs = None  # e.g. {"JCA": ".../over_d0.50_h0.06_s0.csv", "JCA*": "..."}""", [
        """report = analysis.load_eval(Path(eval_dir) / "eval.json")
csvs = sorted((Path(eval_dir) / "csv").glob("*.csv"))
fig = analysis.plot_trajectories(csvs)""",
        """fig = analysis.plot_takeoff_torques(csvs[0])""",
        """fig = analysis.plot_landing_errors(report["summary"])""",
        """fig = analysis.plot_roll(roll_csvs or {Path(csvs[0]).stem: csvs[0]})""",
    ]),
    "energy": ("# Energy: jumping versus walking\n\nMean energy per episode and per 10 cm "
               "travelled, from `eval.py --json` reports of a jumping and a walking policy.",
               """evals = {"jump": "../results/smoke/eval/eval.json",
         "walk": "../results/smoke/walk_eval/eval.json"}""", [
        """rows = analysis.energy_table({k: analysis.load_eval(v) for k, v in evals.items()})
rows""",
        """fig = analysis.plot_energy(rows)""",
        """jump, walk = (next(r for r in rows if r["policy"] == k) for k in ("jump", "walk"))
print(analysis.energy_saving_text(jump, walk))""",
    ]),
}


def build(title: str, params: str, cells: list[str]) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    param_cell = nbformat.v4.new_code_cell(params)
    param_cell.metadata["tags"] = ["parameters"]
    nb.cells = [nbformat.v4.new_markdown_cell(title), param_cell,
                nbformat.v4.new_code_cell(COMMON)] + [nbformat.v4.new_code_cell(c) for c in cells]
    return nb


def main():
    for name, (title, params, cells) in NOTEBOOKS.items():
        nbformat.write(build(title, params, cells), OUT / f"{name}.ipynb")
        print("wrote", OUT / f"{name}.ipynb")


if __name__ == "__main__":
    main()
