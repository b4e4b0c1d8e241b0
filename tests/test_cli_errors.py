"""A newcomer's mistakes with train.py end in one clear line and exit 2, never a traceback; a
finished run resumed says so; a normal resume prints no spurious warning."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def train(*args):
    return subprocess.run([sys.executable, "train.py", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def assert_one_line_error(proc, *words):
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("train.py: "), lines
    assert all(w in lines[0] for w in words), lines[0]


def test_an_existing_run_dir_and_a_missing_resume_are_one_line_each(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "notes.txt").write_text("mine")
    assert_one_line_error(train("smoke", "--run-dir", tmp_path / "run"), "--overwrite", "--resume")
    assert (tmp_path / "run" / "notes.txt").read_text() == "mine"  # nothing of it touched
    assert_one_line_error(train("smoke", "--resume", tmp_path / "none"), "config.json")


def test_help_names_the_presets_and_the_way_to_every_option():
    proc = train("--help")
    assert proc.returncode == 0
    assert "smoke" in proc.stdout and "fast" in proc.stdout
    assert "python train.py PRESET --help" in proc.stdout.replace("\n", " ")


def test_a_finished_run_resumed_says_so_without_warnings(smoke_run):
    proc = train("smoke", "--resume", smoke_run, "--no-progress")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "nothing to do" in proc.stdout and "--total-env-steps" in proc.stdout
    assert "Metadata file does not exist" not in proc.stderr + proc.stdout


def test_a_resume_whose_checkpoints_do_not_restore_is_one_line(smoke_run, tmp_path):
    """Checkpoints of another training state (here: a config.json edited to other critic
    widths, as a run of another version would read) are refused before anything trains."""
    run = tmp_path / "run"
    shutil.copytree(smoke_run, run)
    config = json.loads((run / "config.json").read_text())
    config["critic_hidden"] = [16, 16]
    (run / "config.json").write_text(json.dumps(config))
    proc = train("smoke", "--resume", run, "--no-progress", "--total-env-steps", 10_000)
    assert_one_line_error(proc, "does not fit this run's training state", "--warm-start")


def test_option_help_reads_as_prose():
    from locust_mjx.core.cli_help import prose

    assert prose("a run directory, whose ``agent/`` every\n    checkpoint writes\n\nSecond.") == (
        "a run directory, whose 'agent/' every checkpoint writes\n\nSecond.")
    text = train("smoke", "--help").stdout
    assert "``" not in text
    # the --warm-start help, once broken after 'every', now runs on into 'checkpoint writes'
    flat = " ".join(line.strip(" │") for line in text.splitlines())
    assert "'agent/' every checkpoint writes" in " ".join(flat.split())


def test_a_value_a_config_refuses_is_one_line_without_internal_names(tmp_path):
    proc = train("smoke", "--run-dir", tmp_path / "r", "--env.tasks.types", "bogus")
    assert_one_line_error(proc, "TaskRanges.types", "'bogus'", "choose from")
    assert "tyro" not in proc.stderr and not (tmp_path / "r").exists()


def test_module_commands_print_a_refused_value_as_one_line(capsys):
    import dataclasses

    from locust_mjx.core.cli_help import run_command

    @dataclasses.dataclass
    class Options:
        rate: float = 1.0
        """a rate"""

        def __post_init__(self):
            if self.rate <= 0:
                raise ValueError(f"Options.rate = {self.rate} must be > 0")

    assert run_command(Options, lambda cfg: 0, args=["--rate", "-1"]) == 2
    assert capsys.readouterr().err.strip().endswith(": Options.rate = -1.0 must be > 0")
    assert run_command(Options, lambda cfg: 7 if cfg.rate == 2 else 0, args=["--rate", "2"]) == 7


def test_module_commands_are_named_as_the_user_ran_them():
    from locust_mjx.core.cli_help import command_name

    assert command_name("/site/locust_mjx/run/curve.py") == "python -m locust_mjx.run.curve"
    assert command_name("/repo/eval.py") == "eval.py"
    assert command_name("/site/locust_mjx/bench/__main__.py") == "python -m locust_mjx.bench"
    # a checkout in a folder named like the package: its scripts are scripts
    assert command_name("/home/me/locust_mjx/eval.py") == "eval.py"
    assert command_name("/home/locust_mjx/locust_mjx/evaluate/aim_fit.py") == \
        "python -m locust_mjx.evaluate.aim_fit"


def test_bench_merge_refuses_a_file_that_is_no_benchmark_in_one_line(tmp_path):
    bad, broken = tmp_path / "eval.json", tmp_path / "broken.json"
    bad.write_text('{"summary": []}')
    broken.write_text("{")
    for path, words in ((bad, ("is not a benchmark file",)), (broken, ("is not JSON",)),
                        (tmp_path / "none.json", ("no such benchmark file",))):
        proc = subprocess.run([sys.executable, "-m", "locust_mjx.bench.merge", str(path)], cwd=ROOT,
                              capture_output=True, text=True, timeout=300)
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        assert proc.returncode == 1 and len(lines) == 1, proc.stderr[-2000:]
        assert lines[0].startswith("python -m locust_mjx.bench.merge: "), lines
        assert all(w in lines[0] for w in (path.name, *words)), lines[0]
