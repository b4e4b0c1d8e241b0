"""Typed training configuration and its presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from locust_mjx.core.serialize import from_json, to_json  # noqa: F401  (to_json re-exported for runs)
from locust_mjx.env.config import (
    AUTO_IMPL,
    CPU_IMPL,
    LEGACY_FIELDS,
    TRAIN_PHYSICS,
    WALK_WEIGHTS,
    EnvConfig,
    RewardWeights,
    walk_config,
)
from locust_mjx.env.tasks import GRID_OBSTACLE_X, FixedTask, TaskRanges
from locust_mjx.learn.agents.a2c import A2CConfig
from locust_mjx.learn.agents.ddpg import DDPGConfig
from locust_mjx.learn.agents.ppo import PPOConfig
from locust_mjx.learn.agents.sac import SACConfig
from locust_mjx.learn.learners import learner, names
from locust_mjx.learn.onpolicy import OnPolicyConfig
from locust_mjx.learn.training import LoopConfig

# the choices of --algo: the learners registered in locust_mjx.learn.learners
Algo = Literal[names()]
DEFAULT_EVAL_TASKS = (FixedTask("over", 0.5, 0.06, 0.06, 0.2), FixedTask("down", 0.5, 0.06),
                      FixedTask("up", 0.5, 0.06, 0.06, 0.3))
# the accuracy grid of docs/results.md (eval.py's defaults for the obstacle): the gpu preset
# watches every one of its tasks in training
GRID_EVAL_TASKS = tuple(FixedTask(kind, d, 0.06, 0.06, GRID_OBSTACLE_X[kind])
                        for kind in ("over", "down", "up")
                        for d in (0.4, 0.5, 0.6, 0.7))


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    total_env_steps: int = 20_000
    """stop after this many transitions (all envs together; a resumed or warm-started run's
    earlier ones included)"""
    seed: int = 0
    """random seed of the run"""
    run_dir: Path | None = None
    """where outputs go; default runs/<preset>-<time>"""
    overwrite: bool = False
    """allow writing into an existing run directory (its old files are replaced)"""
    resume: Path | None = None
    """continue the run in this directory from its latest checkpoint (uses its config.json)"""
    warm_start: Path | None = None
    """start this new run from a learner snapshot (a run directory, whose ``agent/`` every
    checkpoint writes, or that directory): networks, optimiser state, temperature and observation
    normaliser continue, and so do the counts of env steps, epochs and wall time; the replay
    buffer starts empty and is refilled by ``loop.prefill_steps`` steps of the snapshot's policy.
    For continuing on another machine, where the checkpoint's replay buffer is too big to carry
    (sac, jca-star, ddpg)"""
    eval_every: int = 10
    """epochs between evaluations on the fixed eval tasks (0: only at the end)"""
    eval_seeds: int = 2
    """noisy initial states per eval task"""
    eval_tasks: tuple[FixedTask, ...] = DEFAULT_EVAL_TASKS
    """the fixed tasks of evaluation"""
    checkpoint_every: int = 10
    """epochs between checkpoints (and one at the end; 0: only at the end). A checkpoint holds
    the replay buffer: at 4M transitions writing one holds training up 7-11 s on one H100"""
    keep_top: int = 0
    """also keep the policies of this many best in-training evaluations, each in
    ``policy-top/<env steps>/`` (0: none): the evaluation's few noisy MJX starts rank them
    roughly, so ``python -m locust_mjx.run.pick`` can choose among them in CPU MuJoCo on more starts"""
    snapshot_every_s: float = 0.0
    """also export the policy every this many seconds of wall clock, each in
    ``policy-time/<wall seconds>-<env steps>/`` (0: never), for the time-to-target curve of
    ``python -m locust_mjx.run.curve``"""
    actor_hidden: tuple[int, ...] = (256, 256)
    critic_hidden: tuple[int, ...] = (256, 256)
    env: EnvConfig = field(default_factory=EnvConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    algo: Algo = "sac"
    """the learner: sac (the jumping control algorithm, SAC with the stage incentive mechanism),
    jca-star (the same SAC with env.sim off), ddpg (off-policy, the loop of sac), a2c
    (on-policy, the onpolicy loop), ppo (brax's PPO); docs/training.md"""
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    """DDPG's update (algo ddpg)"""
    a2c: A2CConfig = field(default_factory=A2CConfig)
    """A2C's update (algo a2c)"""
    onpolicy: OnPolicyConfig = field(default_factory=OnPolicyConfig)
    """rollouts of the on-policy loop (algo a2c; its envs: loop.num_envs)"""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """brax PPO's settings (algo ppo; its envs: loop.num_envs)"""
    progress: bool = True
    """show a live progress bar"""
    devices: int | None = None
    """devices to train on, data-parallel (envs, replay and batch split evenly; one set of
    parameters); None: every device JAX sees (all hosts' under --distributed)"""
    distributed: bool = False
    """multi-host: call jax.distributed.initialize() first; every host runs the same command
    with the same --run-dir on a shared filesystem (docs/scaling.md)"""
    time_limit_min: float | None = None
    """stop after this many minutes of wall time (then evaluate, checkpoint and export as at
    the end); resume later with --resume"""
    threads: int | None = None
    """CPU threads that step the envs under env.impl 'mujoco' (None: every core this process
    may use; the learner's JAX uses them too, between env steps)"""
    compile_ahead: bool | None = None
    """compile the evaluation and the training epoch in threads of their own while the
    prefill compiles and runs (False: each program compiles when first called, one after
    another); None: where JAX's default backend is an accelerator, whose host cores are
    otherwise idle while it compiles (on 2 CPU cores the compiles only compete).
    ``tools/compile_ahead_bench.py`` measures the difference"""

    def compiles_ahead(self) -> bool:
        """Whether the run compiles ahead (``compile_ahead``, None resolved for this machine)."""
        import jax  # the config itself stays importable without initialising a backend

        return jax.default_backend() != "cpu" if self.compile_ahead is None else self.compile_ahead

    sweep: tuple[str, ...] = ()
    """train several variants side by side in one compiled program on one device, each a run
    directory of its own under --run-dir (docs/training.md): each item ``setting=value,...``
    (every combination of the items' values is a variant) or a JSON file listing ``{setting:
    value}`` objects, e.g. ``--sweep seed=0,1,2 sac.ema-decay=0.99,0.999``"""
    sweep_vmap: bool = False
    """with --sweep: step the variants that differ only in their seed as one vmapped
    computation (their envs, replay buffers and updates batched along a new leading axis)
    instead of one after another in the program; on a GPU this gives the kernels several
    times the work per launch. A variant then matches the same config run alone to float
    rounding, not bit for bit"""

    def __post_init__(self):
        entry = learner(self.algo)
        if not entry.sim and self.env.sim:
            # JCA* is defined by the env, so the saved config must say sim=False; setting it here
            # (not in the CLI) keeps every way of building a config consistent
            object.__setattr__(self, "env", dataclasses.replace(self.env, sim=False))
        if self.total_env_steps < 1:
            raise ValueError(f"TrainConfig.total_env_steps = {self.total_env_steps} must be >= 1")
        if self.warm_start is not None and entry.snapshot is None:
            raise ValueError(f"TrainConfig.warm_start: algo {self.algo!r} has no learner snapshot "
                             f"({', '.join(n for n in names() if learner(n).snapshot)} do)")
        if self.env.impl == "warp" and (not entry.warp or (self.devices or 1) > 1
                                        or self.distributed):
            raise ValueError("TrainConfig: env.impl='warp' steps the whole batch of envs as one "
                             "Warp Data, on one device (the first, where --devices is not "
                             f"given); algo {self.algo!r}, --devices > 1 and --distributed "
                             "split the batch themselves: use env.impl='jax' for those")
        if self.env.impl == CPU_IMPL and (not entry.host_env or (self.devices or 1) > 1
                                          or self.distributed or self.sweep):
            raise ValueError("TrainConfig: env.impl='mujoco' steps the envs in CPU MuJoCo for the "
                             f"off-policy learners ({', '.join(names(host_env=True))}) on one "
                             "device; for another algo, --devices > 1, --distributed or --sweep "
                             "pass --env.impl jax")
        if entry.check is not None:
            entry.check(self)
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"TrainConfig.threads = {self.threads} must be >= 1 (or None: every "
                             "core)")
        if self.devices is not None and self.devices < 1:
            raise ValueError(f"TrainConfig.devices = {self.devices} must be >= 1 (or None: all)")
        if (self.eval_seeds < 1 or self.checkpoint_every < 0 or self.eval_every < 0
                or self.keep_top < 0 or not self.snapshot_every_s >= 0):
            raise ValueError("TrainConfig: eval_seeds must be >= 1, checkpoint_every, "
                             "eval_every, keep_top and snapshot_every_s >= 0 (got "
                             f"{self.eval_seeds}, {self.checkpoint_every}, {self.eval_every}, "
                             f"{self.keep_top}, {self.snapshot_every_s})")

    def env_steps_per_epoch(self) -> int:
        return learner(self.algo).env_steps_per_epoch(self)

    def grad_steps_per_epoch(self) -> int:
        return learner(self.algo).grad_steps_per_epoch(self)

    def epochs_left(self, env_steps_done: int, *, at_least_one: bool) -> int:
        """Epochs still to run once ``env_steps_done`` transitions are in (the prefill, and a
        warm start's snapshot and refill, included). The budget is in env steps, not epochs, so
        that a run continued with another epoch size (a GPU run warm-started on a laptop) still
        stops at ``total_env_steps``."""
        left = -(-(self.total_env_steps - env_steps_done) // self.env_steps_per_epoch())
        return max(int(at_least_one), left)


def saved_config(data: dict) -> TrainConfig:
    """The TrainConfig of a run's config.json. Runs written while the on-policy loop and PPO
    kept envs counts of their own (``onpolicy.num_envs``, ``ppo.num_envs``) read as
    ``loop.num_envs``: the count their learner stepped; runs written before
    ``EnvConfig.max_contacts`` read as None, since their MJX solved every candidate contact."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    if isinstance(data.get("env"), dict):
        data["env"] = {**LEGACY_FIELDS, **data["env"]}
    for name in ("onpolicy", "ppo"):
        count = data.get(name, {}).pop("num_envs", None)
        if count is not None and data.get("algo") == ("a2c" if name == "onpolicy" else name):
            data.setdefault("loop", {})["num_envs"] = count
    return from_json(TrainConfig, data)


# the walks the issue asks for (docs/walking.md): flat ground to 50 cm and to 70 cm
WALK_EVAL_TASKS = (FixedTask("flat", 0.5), FixedTask("flat", 0.7))

# the training presets randomise the robot's physics (docs/robustness.md)
JUMP = EnvConfig(physics=TRAIN_PHYSICS)


def _jump(types_: tuple[str, ...]) -> EnvConfig:
    return EnvConfig(tasks=TaskRanges(types=types_), physics=TRAIN_PHYSICS)


SMOKE = TrainConfig(
    total_env_steps=4000, env=JUMP, eval_every=0, eval_seeds=1, checkpoint_every=5,
    actor_hidden=(32, 32), critic_hidden=(32, 32), eval_tasks=DEFAULT_EVAL_TASKS[:1],
    loop=LoopConfig(num_envs=8, steps_per_epoch=50, updates_per_step=1, prefill_steps=50,
                    replay_capacity=10_000), sac=SACConfig(batch_size=64),
    ddpg=DDPGConfig(batch_size=64),
    ppo=PPOConfig(unroll_length=8, batch_size=8, num_minibatches=4, num_evals=4))
# The cpu presets step their envs in CPU MuJoCo on a machine without an accelerator (env.impl
# 'auto'; MJX elsewhere), sized for a laptop. There an env step costs far less than a gradient
# step (a control step of one env about 0.2 ms of 2 cores, a gradient step of 256 about 4 ms):
# 128 envs and 3 gradient steps of 256 per vectorised step (a replay ratio of 6; the 32-env MJX
# preset before had 16, the gpu preset 8) make about as many gradient steps per second as 64
# envs and 2 did, on twice the experience per step, the learner a third of the time
# (docs/performance.md, "Training on CPU MuJoCo"); 3 M env steps take 16-18 minutes on 2 cores.
CPU_ENV = dataclasses.replace(JUMP, impl=AUTO_IMPL)
CPU = TrainConfig(
    total_env_steps=3_000_000, env=CPU_ENV, eval_every=20, checkpoint_every=20,
    actor_hidden=(128, 128), critic_hidden=(128, 128),
    loop=LoopConfig(num_envs=128, steps_per_epoch=100, updates_per_step=3, prefill_steps=100,
                    replay_capacity=500_000), sac=SACConfig(batch_size=256),
    ppo=PPOConfig(batch_size=64))
GPU = TrainConfig(
    # evaluations pick policy-best/: every 5 epochs (about 2 M steps), 8 starts per task
    total_env_steps=50_000_000, env=JUMP, eval_every=5, checkpoint_every=10, eval_tasks=GRID_EVAL_TASKS,
    eval_seeds=8, keep_top=5, snapshot_every_s=60.0,
    loop=LoopConfig(num_envs=4096, steps_per_epoch=100, updates_per_step=8, prefill_steps=50,
                    replay_capacity=4_000_000), sac=SACConfig(batch_size=4096, actor_lr=1e-3,
                                                               critic_lr=1e-3),
    ppo=PPOConfig(batch_size=1024, num_minibatches=32, num_updates_per_batch=4))
# The fast from-scratch recipe (FastTD3 / Parallel Q-Learning style): the gpu preset with
# LayerNorm critics, 3-step returns, an EMA of the actor for evaluation and export, and 4x the
# batch and 2x the updates per vectorised step, and a 20-step hold. Not yet tuned one change at
# a time; the reasons for each value:
# - batch 16384, 16 updates per step: replay ratio 16 * 16384 / 4096 = 64 samples per collected
#   transition (the gpu preset's 8), FastTD3's MuJoCo Playground ratio (1024 envs, batch 32768, 2
#   updates). At the gpu preset the env step dominates an epoch: halving the batch gained only
#   4% (docs/performance.md), so the batch-proportional network work is about 8% of it, and 8x
#   that work should make an epoch some 1.5-2x as long (an estimate, to be measured);
# - LayerNorm critics: what keeps Q stable at such replay ratios and learning rates (RLPD, BRO,
#   SimBa); the gpu preset's 1e-3 learning rates are kept;
# - 3-step returns: FastTD3's setting for its IsaacLab humanoid locomotion tasks; the landing's
#   terminal reward terms travel back 3 control steps per backup instead of 1, for the bias of
#   replaying 3 steps of an older policy's actions;
# - EMA 0.999: an average over about 1000 actor steps, under one epoch (1600 of them) and
#   about an eighth of the 8000 between evaluations, so the evaluated policy lags the learner
#   by under an epoch while the step-to-step jitter of the greedy policy is averaged out;
# - a 20-step hold (0.2 s) before the policy acts, as the shipped policy's: the noisy start
#   settles onto its feet under the hold PD first;
# - the landing-precision term at weight 1 (``RewardWeights.landing``): the settle bonus's 3 cm
#   scale paid on every step after touch-down, where the bonus itself comes in a few % of
#   training episodes (a stochastic policy seldom comes to rest); measured against the same
#   recipe without it: a grid mean of 1.42 cm against 2.63 cm (docs/training.md);
# - a time limit of 8.8 minutes: the run stops at the first epoch past it (about 8.9 minutes on
#   one H100, compiles included), and the final evaluation, checkpoint and export follow, inside
#   10 minutes of wall clock (``--time-limit-min`` overrides it).
# - a categorical critic (``SACConfig.distributional``, 101 atoms on [-100, 200]): on the same
#   seed and card it lands over 3 cm in fewer of the 720 reporting starts than the scalar critic,
#   3.2% against 3.9% (seed 0, H100) and 0.7% against 9.6% (seed 1, H200), on 2-15% fewer env
#   steps in the same time (each update costs more).
# - a checkpoint only at the end (``checkpoint_every`` 0): writing one of the 4M-transition
#   replay buffer holds training up 7-11 s on one H100 (the epoch after a checkpoint and an
#   evaluation takes 18-22 s, after an evaluation alone 11 s; results/gpu_fast_c51_s2_h100/
#   metrics.jsonl), some 3-4 epochs of a run at every 10. The runs below checkpointed every 10
#   epochs, the one setting in which they differ from the preset.
# Measured: results/gpu_fast_c51_h100 and results/gpu_fast_c51_s1_h200; with the scalar critic
# (FAST_SCALAR), results/gpu_fast_landing_h100 and results/gpu_fast_long_h200/chunk1, and without
# the landing term, results/gpu_fast_h100 (docs/training.md, "Time to target").
FAST_SCALAR = dataclasses.replace(
    GPU, time_limit_min=8.8, checkpoint_every=0,
    env=dataclasses.replace(JUMP, hold_steps=20, weights=RewardWeights(landing=1.0)),
    loop=dataclasses.replace(GPU.loop, updates_per_step=16, n_step=3),
    sac=dataclasses.replace(GPU.sac, batch_size=16384, critic_layer_norm=True, ema_decay=0.999))
FAST = dataclasses.replace(FAST_SCALAR, sac=dataclasses.replace(FAST_SCALAR.sac, distributional=True))

# The walking task on the fast recipe with its scalar critic (the categorical critic's atoms
# span the jump's returns), and the settings of the CPU walker's last stage
# (results/cpu_walk_109m): 12-second episodes so that a 70 cm walk fits in training, and the
# flight penalty at 5 against the short hops a walk with 1 learned there (docs/walking.md).
FAST_WALK = dataclasses.replace(
    FAST_SCALAR, eval_tasks=WALK_EVAL_TASKS,
    env=walk_config(physics=TRAIN_PHYSICS, episode_seconds=12.0,
                    weights=dataclasses.replace(WALK_WEIGHTS, flight=5.0)))

PRESETS: dict[str, tuple[str, TrainConfig]] = {
    "smoke": ("8 envs, 4000 steps: a CI-sized end-to-end run (minutes on 2 CPU cores)", SMOKE),
    "smoke-walk": ("smoke, on the walking task", dataclasses.replace(
        SMOKE, env=walk_config(physics=TRAIN_PHYSICS), eval_tasks=WALK_EVAL_TASKS[:1])),
    "cpu": ("128 envs, a laptop-sized run; CPU MuJoCo on a machine without an accelerator", CPU),
    "cpu-over": ("cpu, jump-over tasks only", dataclasses.replace(
        CPU, env=dataclasses.replace(_jump(("over",)), impl=AUTO_IMPL),
        eval_tasks=DEFAULT_EVAL_TASKS[0:1])),
    "cpu-walk": ("cpu, the walking task", dataclasses.replace(
        CPU, env=walk_config(physics=TRAIN_PHYSICS, impl=AUTO_IMPL), eval_tasks=WALK_EVAL_TASKS)),
    "gpu": ("4096 envs on one accelerator, every jump type", GPU),
    "fast": ("gpu, the fast from-scratch recipe: LayerNorm critics, 3-step returns, an EMA of the "
             "actor for evaluation and export, a categorical critic, batch 16384 and 16 updates "
             "per step, a 20-step hold, the landing-precision term, 8.8 minutes", FAST),
    "fast-walk": ("fast, on the walking task: 12 s episodes and the flight penalty at 5, the CPU "
                  "walker's last settings", FAST_WALK),
    "over": ("gpu, jump-over tasks only", dataclasses.replace(
        GPU, env=_jump(("over",)), eval_tasks=DEFAULT_EVAL_TASKS[0:1])),
    "down": ("gpu, jump-down tasks only", dataclasses.replace(
        GPU, env=_jump(("down",)), eval_tasks=DEFAULT_EVAL_TASKS[1:2])),
    "up": ("gpu, jump-up tasks only", dataclasses.replace(
        GPU, env=_jump(("up",)), eval_tasks=DEFAULT_EVAL_TASKS[2:3])),
    "all": ("gpu, every type including flat", dataclasses.replace(GPU, env=_jump(
        ("over", "down", "up", "flat")))),
    "walk": ("gpu, the walking task (docs/walking.md)", dataclasses.replace(
        GPU, env=walk_config(physics=TRAIN_PHYSICS), eval_tasks=WALK_EVAL_TASKS)),
}
