"""A training run: the loop over epochs of a learner's trainer, and the bookkeeping after each
(logs, evaluations, checkpoints, exported and kept policies, the time limit) in its run
directory (:mod:`locust_mjx.run.layout`)."""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from tensorboardX import SummaryWriter
from tqdm import tqdm

from locust_mjx.constants import METRICS_NAME
from locust_mjx.core.serialize import to_json
from locust_mjx.env.config import PhysicsRanges
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.evaluate import mjx as mjx_eval
from locust_mjx.learn.agents.common import policy_state
from locust_mjx.learn.learners import learner
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.parallel import pick_devices
from locust_mjx.learn.policy import export_policy
from locust_mjx.learn.snapshot import SNAPSHOT_DIR, load_snapshot, read_meta, save_snapshot
from locust_mjx.run.checkpoint import Checkpointer
from locust_mjx.run.config import TrainConfig
from locust_mjx.run.layout import TIME_DIR, prepare_run_dir
from locust_mjx.run.ranking import Kept

COMPILING = ("compiling the training programs: the first epoch includes it (about 1-3 minutes on "
             "a 2-core CPU with an empty compilation cache, seconds once cached)")
def check_warm_start(cfg: TrainConfig) -> None:
    """Refuse a warm start that cannot run before its run directory is made."""
    env = LocustEnv(cfg.env)
    net = NetworkConfig(env.observation_size, env.action_size, cfg.actor_hidden, cfg.critic_hidden)
    read_meta(cfg.warm_start, algo=cfg.algo, network=net.to_json())
    # the agent's settings can change its state's shapes (a categorical critic, an actor EMA):
    # restored into the shapes of this run's agent (not computed, only traced), so that a
    # mismatch is refused here, with the leaf it concerns, and not after the compiles
    entry = learner(cfg.algo)
    agent = entry.make_agent(net, getattr(cfg, entry.settings))
    like = jax.eval_shape(agent.init, jax.random.PRNGKey(0))
    _, meta = load_snapshot(cfg.warm_start, like, algo=cfg.algo, network=net.to_json())
    if int(meta["env_steps"]) >= cfg.total_env_steps:
        raise ValueError(f"--warm-start {cfg.warm_start}: the snapshot has already trained "
                         f"{meta['env_steps']} env steps ({meta['epoch']} epochs), as many as "
                         f"--total-env-steps {cfg.total_env_steps} asks for: raise it (it "
                         "counts the snapshot's steps too)")


def _specs(tree, sharding=None):
    """The shapes, dtypes and placements (``sharding``, else each array's own) to compile a
    program for ahead of its first call."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(
        x.shape, x.dtype, sharding=x.sharding if sharding is None else sharding,
        weak_type=x.weak_type), tree)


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
        self._evaluate = jax.jit(lambda state, key: mjx_eval.greedy_episode_ends(
            eval_env, self.agent, state, self.eval_tasks, key, cfg.env.episode_steps()))
        self._evaluate_compiled: Future | None = None
        self._epoch_compiled: Future | None = None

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

    def _start(self, compile_epoch: bool = False) -> Start:
        """The carry to train on, its epoch, the wall-clock seconds already spent on it, and
        whether it came from a checkpoint; with ``compile_epoch``, the epoch's program compiles
        meanwhile (:meth:`_compile_ahead`)."""
        carry = self.trainer.init(jax.random.PRNGKey(self.cfg.seed))
        if self.cfg.compiles_ahead():
            self._compile_ahead(carry, compile_epoch)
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

    def _evaluation_key(self, env_steps: int) -> jax.Array:
        # fresh starts at every evaluation (keyed by the env steps done), so that policy-best is
        # not the policy that happens to suit one fixed set of starts
        return jax.random.fold_in(jax.random.PRNGKey(self.cfg.seed + 1), env_steps % (2**31 - 1))

    def _compile_ahead(self, carry, epoch: bool) -> None:
        """Compile the evaluation, and with ``epoch`` the training epoch, in threads of their
        own, beside the prefill's compile and run (the compiler leaves Python's lock): compiled
        when first called, one after another, the prefill's and the epoch's took 41-139 s
        before the first epoch ended on one H100, and the evaluation's held training up 11-37 s
        more at the first evaluation."""
        pool = ThreadPoolExecutor(2, thread_name_prefix="compile")
        device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
        evaluation = _specs((carry.agent, self._evaluation_key(0)), device)
        self._evaluate_compiled = pool.submit(lambda: self._evaluate.lower(*evaluation).compile())
        # a loop that steps its envs on the host has no one program for its epoch
        lower = getattr(self.trainer.epoch, "lower", None)
        if epoch and lower is not None:
            specs = _specs(carry)
            self._epoch_compiled = pool.submit(lambda: lower(specs).compile())
        pool.shutdown(wait=False)

    def evaluate(self, carry) -> dict:
        # evaluation is small: one local device runs it, whatever the training layout
        agent = jax.device_put(carry.agent, jax.local_devices()[0])
        key = self._evaluation_key(int(getattr(carry, "env_steps", 0)))
        evaluate = (self._evaluate if self._evaluate_compiled is None
                    else self._evaluate_compiled.result())
        out = jax.device_get(evaluate(agent, key))
        return mjx_eval.summarize(out, [t.distance for t in self.cfg.eval_tasks], self.cfg.eval_seeds)

    def train(self) -> Path:
        if self.learner.own_loop is not None:
            return self.learner.own_loop(self)
        p = self.open(compile_epoch=True)
        epoch = self.trainer.epoch if self._epoch_compiled is None else self._epoch_compiled.result()
        try:
            while p.epoch < p.epochs:
                t0 = time.perf_counter()
                p.carry, metrics = epoch(p.carry)
                metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                self.end_epoch(p, metrics, time.perf_counter() - t0, self.out_of_time(p))
                if p.stopped:
                    break
        finally:
            self.close(p)
        return self.run_dir

    def open(self, compile_epoch: bool = False) -> Progress:
        """Start or restore the carry, and open the logs: what :meth:`end_epoch` continues
        (``compile_epoch``: for :meth:`train`, which steps ``trainer.epoch``)."""
        cfg, t_start = self.cfg, time.perf_counter()
        self.kept = Kept(self.run_dir, cfg.keep_top, self.export) if self.main_process else None
        if self.main_process:
            print(f"run directory: {self.run_dir}", flush=True)
            if cfg.resume is None:
                print(COMPILING, flush=True)
        carry, epoch, wall_before, restored = self._start(compile_epoch)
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
                self.kept.keep_if_best(carry, metrics)
                self.kept.keep_if_top(carry, metrics)
        if (cfg.checkpoint_every and epoch % cfg.checkpoint_every == 0) or last:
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

    def _log(self, writer, log, metrics: dict) -> None:
        if writer is None:
            return
        step = metrics["env_steps"]
        for k, v in metrics.items():
            if isinstance(v, float) and np.isfinite(v):
                writer.add_scalar(k, v, step)
        log.write(json.dumps(metrics) + "\n")
        log.flush()
