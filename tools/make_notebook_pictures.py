"""Save one picture per analysis notebook (made by the same locust_mjx.evaluate.analysis calls, on the
results shipped in results/) for the README: ``python tools/make_notebook_pictures.py``."""

from __future__ import annotations

from pathlib import Path

from locust_mjx.evaluate import analysis

ROOT = Path(__file__).resolve().parents[1]
RESULTS, OUT = ROOT / "results" / "smoke", ROOT / "docs" / "img"


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    analysis.plot_learning_curves({"JCA (smoke)": RESULTS / "run"}).savefig(
        OUT / "nb_training.png", dpi=90)
    report = analysis.load_eval(RESULTS / "eval" / "eval.json")
    analysis.plot_landing_errors(report["summary"]).savefig(OUT / "nb_jumps.png", dpi=90)
    rows = analysis.energy_table({"jump": report,
                                  "walk": analysis.load_eval(RESULTS / "walk_eval" / "eval.json")})
    analysis.plot_energy(rows).savefig(OUT / "nb_energy.png", dpi=90)
    final = analysis.load_comparison(ROOT / "results" / "gpu_compare_fast_h100")
    analysis.plot_flip_study(final).savefig(OUT / "nb_comparison.png", dpi=45)
    print("wrote", *sorted(p.name for p in OUT.glob("nb_*.png")))


if __name__ == "__main__":
    main()
