"""A training run on disk: run directory, config.json, logs, checkpoints, exported policy."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from tensorboardX import SummaryWriter
from tqdm import tqdm

from locust_mjx.agents.common import policy_state
from locust_mjx.checkpoint import Checkpointer
from locust_mjx.config import PhysicsRanges
from locust_mjx.constants import CONFIG_NAME, METRICS_NAME
from locust_mjx.env import LocustEnv
from locust_mjx.learners import learner
from locust_mjx.metrics import tasks_at_target
from locust_mjx.networks import NetworkConfig
from locust_mjx.parallel import pick_devices
from locust_mjx.policy import export_policy
from locust_mjx.serialize import to_json
from locust_mjx.snapshot import SNAPSHOT_DIR, load_snapshot, read_meta, save_snapshot
from locust_mjx.train_config import TrainConfig, saved_config
from locust_mjx.training import evaluate

# policies exported every snapshot_every_s of wall clock, named <wall s>-<env steps>
TIME_DIR = "policy-time"
COMPILING = ("compiling the training programs: the first epoch includes it (about 1-3 minutes on "
             "a 2-core CPU with an empty compilation cache, seconds once cached)")
# the policy of the best in-training evaluation so far, beside the latest one in policy/
BEST_DIR = "policy-best"
# the policies of the run's keep_top best evaluations, one directory each, named by env steps
TOP_DIR = "policy-top"
BEST_KEYS = ("epoch", "env_steps", "eval/tasks_at_target", "eval/worst_task_error_cm",
             "eval/landing_error_cm", "eval/max_landing_error_cm", "eval/flips", "eval/nonfinite")


def eval_score(metrics: dict) -> tuple[float, float]:
    """Higher is better: more eval tasks at the accuracy target, then a smaller worst task error.
    An evaluation with a diverged episode, or without a finite error, ranks below every other."""
    worst = metrics["eval/worst_task_error_cm"]
    if metrics.get("eval/nonfinite", 0) > 0 or not math.isfinite(worst):
        return -math.inf, -math.inf
    return metrics["eval/tasks_at_target"], -worst


def best_so_far(run_dir: Path) -> tuple[float, float] | None:
    """The score of the run's ``policy-best/``, or None where it has none."""
    path = run_dir / BEST_DIR / "policy.json"
    if not path.is_file():
        return None
    try:
        return eval_score(json.loads(path.read_text())["selected"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path} is corrupt or has no 'selected' block ({err!r}): move "
                         f"{path.parent} aside to let this run choose its best policy again") from err


def top_dirs(run_dir: Path) -> list[Path]:
    """The policies kept in the run's ``policy-top/``, earliest first: the directories named by
    env steps (not a .tmp or .old that a run killed mid-write left beside them)."""
    top = run_dir / TOP_DIR
    return sorted(p for p in top.iterdir() if p.name.isdigit()) if top.is_dir() else []


def read_top(run_dir: Path) -> dict[str, tuple[float, float]]:
    """The score of each policy kept in the run's ``policy-top/``, by directory name."""
    scores = {}
    for path in (d / "policy.json" for d in top_dirs(run_dir)):
        if not path.is_file():
            continue
        try:
            scores[path.parent.name] = eval_score(json.loads(path.read_text())["selected"])
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path} is corrupt or has no 'selected' block ({err!r}): move "
                             f"{path.parent} aside to let this run keep its top policies "
                             "again") from err
    return scores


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


def check_warm_start(cfg: TrainConfig) -> None:
    """Refuse a warm start that cannot run before its run directory is made."""
    env = LocustEnv(cfg.env)
    net = NetworkConfig(env.observation_size, env.action_size, cfg.actor_hidden, cfg.critic_hidden)
    meta = read_meta(cfg.warm_start, algo=cfg.algo, network=net.to_json())
    if int(meta["env_steps"]) >= cfg.total_env_steps:
        raise ValueError(f"--warm-start {cfg.warm_start}: the snapshot has already trained "
                         f"{meta['env_steps']} env steps ({meta['epoch']} epochs), as many as "
                         f"--total-env-steps {cfg.total_env_steps} asks for: raise it (it "
                         "counts the snapshot's steps too)")


def eta_text(steady_dts: list[float], epochs_left: int) -> str:
    """The time left from the median of the steady epochs (those after the first, which
    compiles), as h:mm:ss; '?' until there is one."""
    if not steady_dts:
        return "?"
    left = int(round(float(np.median(steady_dts)) * epochs_left))
    return f"{left // 3600}:{left // 60 % 60:02d}:{left % 60:02d}"


class Start(NamedTuple):
    """Where a run's training begins."""

    carry: Any
    epoch: int
    wall_s: float
    """wall-clock seconds already spent on it"""
    restored: bool
    """from a checkpoint (a resume), not a fresh start or a warm start"""


@dataclasses.dataclass
class Progress:
    """A run between two epochs: its carry and counts, and the logs it writes."""

    carry: Any
    epoch: int
    epochs: int
    """the epoch at which it ends"""
    start_epoch: int
    wall_before: float
    """wall-clock seconds spent on it before this process"""
    t_start: float
    writer: Any
    log: Any
    bar: Any
    steady: list = dataclasses.field(default_factory=list)
    """the durations of the epochs after the first (which compiles), for the ETA"""
    stopped: bool = False
    """ended early, by the time limit"""


class Run:
    def __init__(self, cfg: TrainConfig, preset: str = "custom"):
        if cfg.warm_start is not None and cfg.resume is None:
            check_warm_start(cfg)
        self.run_dir, self.cfg = prepare_run_dir(cfg, preset)
        cfg = self.cfg
        self.env = LocustEnv(cfg.env)
        self.net = NetworkConfig(self.env.observation_size, self.env.action_size,
                                 cfg.actor_hidden, cfg.critic_hidden)
        self.learner = learner(cfg.algo)
        self.agent = self.make_agent()
        # a Warp batch is one Data on one device (TrainConfig refuses more): all devices -> one
        devices = pick_devices(1 if cfg.env.impl == "warp" and cfg.devices is None else cfg.devices)
        self.trainer = self.make_trainer(devices if len(devices) > 1 else None)
        self.main_process = jax.process_index() == 0  # the one that writes logs and policies
        self.checkpoints = Checkpointer(self.run_dir / "checkpoints")
        self.eval_tasks = jax.tree.map(lambda *x: jnp.stack(x), *[
            t.to_task() for t in cfg.eval_tasks for _ in range(cfg.eval_seeds)])
        # evaluated on the model as compiled, as eval.py measures by default, whatever the
        # training randomises
        eval_env = (self.env if cfg.env.physics.is_nominal()
                    else LocustEnv(dataclasses.replace(cfg.env, physics=PhysicsRanges())))
        self._evaluate = jax.jit(lambda state, key: evaluate(
            eval_env, self.agent, state, self.eval_tasks, key, cfg.env.episode_steps()))

    def make_agent(self):
        """The agent of the run's learner, with its settings."""
        return self.learner.make_agent(self.net, getattr(self.cfg, self.learner.settings))

    def make_trainer(self, devices):
        """The loop; ``devices`` None: one device, else a data-parallel mesh of them (None for a
        learner with a loop of its own)."""
        if self.learner.make_trainer is None:
            return None
        if devices is not None and not self.learner.devices:
            warnings.warn(f"--algo {self.cfg.algo} trains on one device (of the {len(devices)} "
                          "asked for)", stacklevel=2)
            devices = None
        return self.learner.make_trainer(self.env, self.cfg.env.episode_steps(), self.agent,
                                         self.cfg, devices)

    def _start(self) -> Start:
        """The carry to train on, its epoch, the wall-clock seconds already spent on it, and
        whether it came from a checkpoint."""
        carry = self.trainer.init(jax.random.PRNGKey(self.cfg.seed))
        latest = self.checkpoints.latest_step()
        if latest is not None:
            if self.cfg.resume is None:
                raise FileExistsError(f"{self.run_dir} already holds checkpoints: use --resume")
            latest, saved = self.checkpoints.restore_newest_complete(carry)
            carry = self.trainer.from_saved(saved)
            return Start(carry, latest, self._trim_log(latest) if self.main_process else 0.0,
                         restored=True)
        carry, epoch, wall = (self._warm_start(carry) if self.cfg.warm_start is not None
                              else (self.trainer.prefill(carry), 0, 0.0))
        if self.cfg.resume is not None and self.main_process:
            self._trim_log(epoch)  # stopped before its first checkpoint: those rows are set aside
        return Start(carry, epoch, wall, restored=False)

    def _warm_start(self, carry):
        state, meta = load_snapshot(self.cfg.warm_start, carry.agent, algo=self.cfg.algo,
                                    network=self.net.to_json())
        # a key of its own, so the new run does not replay the first run's random draws
        carry = carry.replace(agent=state, env_steps=jnp.int32(meta["env_steps"]),
                              key=jax.random.fold_in(carry.key, int(meta["epoch"])))
        if hasattr(self.trainer, "shardings"):  # data-parallel: place it as init placed its own
            carry = jax.device_put(carry, self.trainer.shardings)
        else:
            carry = jax.device_put(carry, jax.local_devices()[0])
        return self.trainer.prefill_policy(carry), int(meta["epoch"]), float(meta["wall_s"])

    def save_snapshot(self, carry, metrics: dict) -> None:
        if self.learner.snapshot is not None:
            save_snapshot(self.run_dir / SNAPSHOT_DIR, carry.agent, algo=self.cfg.algo,
                          network=self.net.to_json(),
                          progress={k: metrics[k] for k in ("epoch", "env_steps", "wall_s")})

    def evaluate(self, carry) -> dict:
        # evaluation is small: one local device runs it, whatever the training layout
        agent = jax.device_put(carry.agent, jax.local_devices()[0])
        # fresh starts at every evaluation (keyed by the env steps done), so that policy-best is
        # not the policy that happens to suit one fixed set of starts
        steps = int(getattr(carry, "env_steps", 0))
        key = jax.random.fold_in(jax.random.PRNGKey(self.cfg.seed + 1), steps % (2**31 - 1))
        out = jax.device_get(self._evaluate(agent, key))
        dist, bad = np.asarray(out["distance"]), np.asarray(out["nonfinite"]) > 0
        shape = (len(self.cfg.eval_tasks), self.cfg.eval_seeds)  # episodes are task-major
        # a diverged episode is no landing, and a hit misses the target as the reported tables
        # count it: each counts against its task like a flip
        hit = np.asarray(out["hit"]) > 0
        failed = np.asarray(out["flipped"]) + bad + hit
        per_task, at_target = tasks_at_target(dist.reshape(shape), failed.reshape(shape),
                                              [t.distance for t in self.cfg.eval_tasks])
        return {"eval/return": float(np.mean(out["return"])),
                "eval/landing_error_cm": float(np.mean(dist) * 100),
                "eval/max_landing_error_cm": float(np.max(dist) * 100),
                "eval/worst_task_error_cm": float(np.max(per_task) * 100),
                "eval/tasks_at_target": float(np.sum(at_target)),
                "eval/flips": float(np.sum(out["flipped"])),
                "eval/nonfinite": float(np.sum(bad)),
                "eval/hits": float(np.sum(hit)),
                "eval/settled": float(np.mean(out["settled"]))}

    def train(self) -> Path:
        if self.learner.own_loop is not None:
            return self.learner.own_loop(self)
        p = self.open()
        try:
            while p.epoch < p.epochs:
                t0 = time.perf_counter()
                p.carry, metrics = self.trainer.epoch(p.carry)
                metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                self.end_epoch(p, metrics, time.perf_counter() - t0, self.out_of_time(p))
                if p.stopped:
                    break
        finally:
            self.close(p)
        return self.run_dir

    def open(self) -> Progress:
        """Start or restore the carry, and open the logs: what :meth:`end_epoch` continues."""
        cfg, t_start = self.cfg, time.perf_counter()
        # read before any training, so that a damaged policy-best/ stops a resume at once
        self._best = best_so_far(self.run_dir) if self.main_process else None
        self._top = read_top(self.run_dir) if self.main_process else {}
        if self.main_process:
            print(f"run directory: {self.run_dir}", flush=True)
            if cfg.resume is None:
                print(COMPILING, flush=True)
        carry, epoch, wall_before, restored = self._start()
        self._next_snapshot_s = cfg.snapshot_every_s  # a resumed run's next one may be due now
        # a run restored from a checkpoint may have nothing left to do; a new one (warm-started
        # or not) trains at least one epoch
        epochs = epoch + cfg.epochs_left(int(carry.env_steps), at_least_one=not restored)
        if epoch >= epochs and self.main_process:
            print(f"{self.run_dir} has already trained {int(carry.env_steps)} env steps, its "
                  f"total of {cfg.total_env_steps}: nothing to do (raise --total-env-steps to "
                  "go on)", flush=True)
        elif restored and self.main_process:
            print(COMPILING, flush=True)
        log_here = self.main_process
        writer = SummaryWriter(str(self.run_dir / "tb")) if log_here else None
        log = (self.run_dir / METRICS_NAME).open("a") if log_here else None
        # tqdm's own estimate would count the first epoch's compile: the ETA is ours, from the
        # epochs after it
        bar = tqdm(total=epochs, initial=epoch, disable=not (cfg.progress and log_here), unit="epoch",
                   dynamic_ncols=True, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]")
        return Progress(carry, epoch, epochs, epoch, wall_before, t_start, writer, log, bar)

    def out_of_time(self, p: Progress) -> bool:
        """Past ``time_limit_min`` (every host agreeing, so that all stop at the same epoch)."""
        limit = self.cfg.time_limit_min
        out = limit is not None and time.perf_counter() - p.t_start > 60 * limit
        if jax.process_count() > 1:
            out = bool(multihost_utils.broadcast_one_to_all(out))
        return out

    def end_epoch(self, p: Progress, metrics: dict, dt: float, stop: bool) -> dict:
        """The bookkeeping after one epoch of ``dt`` seconds that left ``p.carry``: its metrics,
        the evaluation, checkpoint and exports that are due, the logs. ``stop``: the last epoch
        (out of time), evaluated, checkpointed and exported as the run's end is."""
        cfg, carry = self.cfg, p.carry
        p.epoch += 1
        epoch = p.epoch
        metrics.update({"env_steps": int(carry.env_steps), "epoch": epoch,
                        "env_steps_per_s": cfg.env_steps_per_epoch() / dt,
                        "grad_steps_per_s": cfg.grad_steps_per_epoch() / dt,
                        "wall_s": p.wall_before + time.perf_counter() - p.t_start,
                        "devices": self.trainer.n_devices})
        last = epoch == p.epochs or stop
        if (cfg.eval_every and epoch % cfg.eval_every == 0) or last:
            metrics.update(self.evaluate(carry))
            if self.main_process:
                self.keep_if_best(carry, metrics)
                self.keep_if_top(carry, metrics)
        if epoch % cfg.checkpoint_every == 0 or last:
            self.checkpoints.save(epoch, self.trainer.to_saved(carry))
            if self.main_process:
                self.export(carry)
                self.save_snapshot(carry, metrics)
        if (self.main_process and cfg.snapshot_every_s > 0
                and metrics["wall_s"] >= self._next_snapshot_s):
            self.export(carry, f"{TIME_DIR}/{metrics['wall_s']:08.1f}-{metrics['env_steps']}")
            self._next_snapshot_s = (metrics["wall_s"] // cfg.snapshot_every_s + 1) \
                * cfg.snapshot_every_s
        self._log(p.writer, p.log, metrics)
        p.steady = p.steady + [dt] if epoch > p.start_epoch + 1 else p.steady
        p.bar.set_postfix(eta=eta_text(p.steady, p.epochs - epoch), steps=metrics["env_steps"],
                          sps=f"{metrics['env_steps_per_s']:.0f}",
                          ret=f"{metrics.get('episode/return', float('nan')):.1f}",
                          err_cm=f"{100 * metrics.get('episode/distance', float('nan')):.1f}")
        p.bar.update(1)
        p.stopped = stop
        return metrics

    def close(self, p: Progress) -> None:
        p.bar.close()
        if p.log is not None:
            p.log.close()
            p.writer.close()
        self.checkpoints.close()

    def _trim_log(self, epoch: int) -> float:
        """Make the metrics log end at the checkpoint that training restarts from, and return
        the wall-clock seconds logged up to it (so that a resumed run's ``wall_s`` keeps
        counting). Rows written after that checkpoint by a run that was killed belong to a
        trajectory that is not continued: they move to ``metrics.orphaned-<epoch>.jsonl``."""
        path = self.run_dir / METRICS_NAME
        if not path.is_file():
            return 0.0
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        kept = [r for r in rows if r["epoch"] <= epoch]
        if len(kept) < len(rows):
            orphans = self.run_dir / f"metrics.orphaned-{epoch}.jsonl"
            orphans.write_text("".join(json.dumps(r) + "\n" for r in rows[len(kept):]))
            path.write_text("".join(json.dumps(r) + "\n" for r in kept))
        return float(kept[-1]["wall_s"]) if kept else 0.0

    def export(self, carry, directory: str = "policy", selected: dict | None = None) -> Path:
        """The deterministic policy (of the actor's moving average where the learner keeps one,
        as evaluation uses: :func:`agents.common.policy_state`)."""
        state = policy_state(carry.agent)
        return export_policy(self.run_dir / directory, state.params.actor, state.normalizer,
                             self.net, to_json(self.cfg.env), selected)

    def _export_swapped(self, carry, directory: Path, metrics: dict) -> None:
        """Export beside ``directory`` and swap it in, so that a run killed mid-write keeps a
        complete policy there."""
        tmp, old = (directory.with_name(directory.name + ext) for ext in (".tmp", ".old"))
        for leftover in (tmp, old):
            shutil.rmtree(leftover, ignore_errors=True)
        self.export(carry, str(tmp.relative_to(self.run_dir)), {k: metrics[k] for k in BEST_KEYS})
        if directory.exists():
            directory.rename(old)
        tmp.rename(directory)
        shutil.rmtree(old, ignore_errors=True)

    def keep_if_top(self, carry, metrics: dict) -> None:
        """Keep this evaluation's policy in ``policy-top/<env steps>/`` while it ranks among the
        run's ``keep_top`` best (a tie with the worst kept one leaves the earlier one), and drop
        the one it pushes out."""
        score = eval_score(metrics)
        n = self.cfg.keep_top
        if n == 0 or score[0] == -math.inf:
            return
        name = f"{int(metrics['env_steps']):012d}"
        others = {k: v for k, v in self._top.items() if k != name}
        if len(others) >= n and score <= min(others.values()):
            return
        self._export_swapped(carry, self.run_dir / TOP_DIR / name, metrics)
        self._top = {**others, name: score}
        while len(self._top) > n:
            # of equal scores the latest goes first, so that a tie keeps the earlier one
            worst = min(self._top, key=lambda k: (self._top[k], -int(k)))
            self._drop_top(worst)
            del self._top[worst]

    def _drop_top(self, name: str) -> None:
        """Renamed aside before it is deleted, so a run killed meanwhile leaves no half-deleted
        policy under a name that counts."""
        gone = self.run_dir / TOP_DIR / (name + ".old")
        shutil.rmtree(gone, ignore_errors=True)
        (self.run_dir / TOP_DIR / name).rename(gone)
        shutil.rmtree(gone)

    def keep_if_best(self, carry, metrics: dict) -> None:
        """Export to ``policy-best/`` when this evaluation beats every earlier one of the run.

        Off-policy training moves the greedy policy between evaluations (the landing error can
        double from one to the next), so the latest policy is not the best one the run made.
        The new export is written beside the old one and swapped in, so a run killed mid-write
        keeps a complete ``policy-best/``."""
        score = eval_score(metrics)
        if score[0] == -math.inf or (self._best is not None and score <= self._best):
            return
        self._export_swapped(carry, self.run_dir / BEST_DIR, metrics)
        self._best = score

    def _log(self, writer, log, metrics: dict) -> None:
        if writer is None:
            return
        step = metrics["env_steps"]
        for k, v in metrics.items():
            if isinstance(v, float) and np.isfinite(v):
                writer.add_scalar(k, v, step)
        log.write(json.dumps(metrics) + "\n")
        log.flush()
