"""Every analysis notebook runs without error: on the results shipped in results/ (their
defaults) and on the artefacts of this test session's smoke run."""

import subprocess
import sys
from pathlib import Path

import papermill
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"


def execute(name, tmp_path, **parameters):
    out = tmp_path / f"{name}-out.ipynb"
    papermill.execute_notebook(str(NOTEBOOKS / f"{name}.ipynb"), str(out), parameters=parameters,
                               cwd=str(NOTEBOOKS), kernel_name="python3", progress_bar=False)
    return out


@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", ["training", "jumps", "energy", "comparison"])
def test_notebook_runs_on_shipped_results(name, tmp_path):
    execute(name, tmp_path)


@pytest.fixture(scope="module")
def smoke_eval(smoke_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("nb_eval")
    proc = subprocess.run([sys.executable, "eval.py", str(smoke_run), "--types", "over", "up",
                           "--seeds", "1", "--json", str(out / "eval.json"), "--csv",
                           str(out / "csv")], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


@pytest.mark.timeout(600)
def test_notebooks_run_on_this_sessions_smoke_run(smoke_run, smoke_eval, tmp_path):
    execute("training", tmp_path, run_dirs={"smoke": str(smoke_run)})
    execute("jumps", tmp_path, eval_dir=str(smoke_eval))
    execute("energy", tmp_path, evals={"jump": str(smoke_eval / "eval.json"),
                                       "walk": str(ROOT / "results/smoke/walk_eval/eval.json")})


def test_notebooks_are_stored_without_outputs():
    import nbformat

    for path in NOTEBOOKS.glob("*.ipynb"):
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None, path.name
