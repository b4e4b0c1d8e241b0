"""A run directory: the names of what a run keeps there, and how a new run's directory is made
or a resumed one reopened (never overwriting a run unless asked).

    RUN_DIR/config.json        the TrainConfig in force (constants.CONFIG_NAME)
    RUN_DIR/metrics.jsonl      one row per epoch (constants.METRICS_NAME), tb/ beside it
    RUN_DIR/checkpoints/       the full training state, for an exact resume
    RUN_DIR/policy/            the latest exported policy
    RUN_DIR/policy-best/       the best in-training evaluation's policy (run.ranking)
    RUN_DIR/policy-top/<N>/    the keep_top best, by env steps
    RUN_DIR/policy-time/<s>-<N>/  one every snapshot_every_s of wall clock
    RUN_DIR/snapshot/          the learner snapshot, for a warm start
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from pathlib import Path

import jax
from jax.experimental import multihost_utils

from locust_mjx.constants import CONFIG_NAME, METRICS_NAME
from locust_mjx.core.serialize import to_json
from locust_mjx.run.config import TrainConfig, saved_config


def eval_rows(run_dir: Path) -> list[dict]:
    """The rows of a run's metrics log that carry an in-training evaluation."""
    lines = (Path(run_dir) / METRICS_NAME).read_text().splitlines()
    return [row for row in map(json.loads, lines) if "eval/return" in row]


# policies exported every snapshot_every_s of wall clock, named <wall s>-<env steps>
TIME_DIR = "policy-time"
# the policy of the best in-training evaluation so far, beside the latest one in policy/
BEST_DIR = "policy-best"
# the policies of the run's keep_top best evaluations, one directory each, named by env steps
TOP_DIR = "policy-top"


def top_dirs(run_dir: Path) -> list[Path]:
    """The policies kept in the run's ``policy-top/``, earliest first: the directories named by
    env steps (not a .tmp or .old that a run killed mid-write left beside them)."""
    top = run_dir / TOP_DIR
    return sorted(p for p in top.iterdir() if p.name.isdigit()) if top.is_dir() else []


def prepare_run_dir(cfg: TrainConfig, preset: str) -> tuple[Path, TrainConfig]:
    """The run directory and the config in force. Never overwrites a run unless asked."""
    if cfg.resume is not None and cfg.warm_start is not None:
        raise ValueError("--resume continues a run in its own directory, --warm-start starts a new "
                         "one from a learner snapshot: pass one of them")
    if cfg.resume is not None:
        run_dir = Path(cfg.resume)
        config_path = run_dir / CONFIG_NAME
        if not config_path.is_file():
            raise FileNotFoundError(f"--resume {run_dir}: no {CONFIG_NAME} there (not a run dir)")
        saved = saved_config(json.loads(config_path.read_text()))
        # the saved run's settings win; only the step budget, the progress bar, the time limit,
        # the devices and the env threads may change (checkpoints depend on neither count)
        return run_dir, dataclasses.replace(saved, total_env_steps=max(
            saved.total_env_steps, cfg.total_env_steps), progress=cfg.progress, resume=run_dir,
            time_limit_min=cfg.time_limit_min, devices=cfg.devices, distributed=cfg.distributed,
            threads=cfg.threads)
    if jax.process_count() > 1:
        # every host runs the same command: the run directory must be named, and only the
        # first host creates it (the others wait for its config.json)
        return _shared_run_dir(cfg, preset)
    return _new_run_dir(cfg, preset)


def _new_run_dir(cfg: TrainConfig, preset: str) -> tuple[Path, TrainConfig]:
    run_dir = Path(cfg.run_dir or Path("runs") / f"{preset}-{time.strftime('%Y%m%d-%H%M%S')}")
    if run_dir.exists() and any(run_dir.iterdir()):
        if not cfg.overwrite:
            raise FileExistsError(f"run directory {run_dir} exists and is not empty: pass "
                                  "--overwrite to replace it or --resume to continue it")
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = dataclasses.replace(cfg, run_dir=run_dir)
    (run_dir / CONFIG_NAME).write_text(json.dumps(to_json(cfg), indent=2))
    return run_dir, cfg


def _shared_run_dir(cfg: TrainConfig, preset: str) -> tuple[Path, TrainConfig]:
    if cfg.run_dir is None:
        raise ValueError("a multi-host run needs --run-dir (the same path on every host)")
    if jax.process_index() == 0:
        _, cfg = _new_run_dir(cfg, preset)
    multihost_utils.sync_global_devices("locust_mjx run directory ready")
    return Path(cfg.run_dir), cfg
