"""The benchmark's command line: which sections run, and at what size."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from locust_mjx.constants import MJX_IMPLS

Section = Literal["mjx", "cpu", "sac", "brax", "sb3", "memory", "solver", "sac_variants",
                  "xla_flags", "backend", "backend_train", "host_train", "randomisation",
                  "contacts"]
SECTIONS: tuple[Section, ...] = ("mjx", "cpu", "sac", "brax", "sb3", "memory", "solver",
                                 "sac_variants", "xla_flags", "backend", "backend_train",
                                 "host_train", "randomisation", "contacts")
# sac_variants and xla_flags compile a training epoch per variant, the backend sections' Warp
# needs an NVIDIA GPU and warp-lang, host_train trains in a child process per back end and core
# count, and randomisation compiles the env twice per batch size: asked for by name only
DEFAULT_SECTIONS: tuple[Section, ...] = SECTIONS[:-6]
IMPLS = MJX_IMPLS
DEFAULT_SAC_VARIANTS = ["baseline", "hidden=128x128", "batch_size=2048", "updates_per_step=4",
                        "precision=highest", "precision=bf16", "num_envs=8192"]
# MJX's documentation suggests the first on NVIDIA GPUs; the second reorders the schedule to hide
# the latency of asynchronous operations (mostly collectives: little to hide on one GPU)
DEFAULT_XLA_VARIANTS = ["baseline", "xla_gpu_triton_gemm_any=true",
                        "xla_gpu_enable_latency_hiding_scheduler=true"]
DEFAULT_VARIANTS = ["baseline", "iterations=4,ls_iterations=8", "iterations=1", "ls_iterations=2",
                    "solver=cg", "timestep=0.002"]


def parse_cap(text: str) -> int | None:
    """A contacts-section cap: ``"none"`` -> None (every candidate contact), ``"24"`` -> 24;
    anything else names the fix."""
    if text.lower() == "none":
        return None
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"BenchConfig.contact_caps: {text!r} is not a whole number >= 1 or none")
    return int(text)


@dataclass
class SacBench:
    """Training throughput of our SAC and of brax's SAC: a preset, with optional overrides
    (None keeps the preset's value); both trainers get the same envs, batch and replay ratio."""

    preset: str = "gpu"
    """a train.py preset (locust_mjx.run.config.PRESETS)"""
    num_envs: int | None = None
    """parallel envs"""
    steps_per_epoch: int | None = None
    """vectorised env steps per epoch"""
    updates_per_step: int | None = None
    """gradient steps per vectorised env step"""
    batch_size: int | None = None
    """SGD batch"""
    prefill_steps: int | None = None
    """vectorised env steps of random actions before learning"""
    replay_capacity: int | None = None
    """transitions the replay buffer holds"""
    hidden: tuple[int, ...] | None = None
    """actor and critic widths"""
    repeats: int = 2
    """timed epochs after the first (compiling) one; the best is reported"""
    brax_eval_envs: int = 16
    """envs of the evaluation brax's trainer runs between epochs (not timed)"""


@dataclass
class Sb3Bench:
    """Stable-Baselines3 SAC on the CPU twin's gymnasium env (one env): what a user would
    otherwise pick. Skipped with a printed reason where stable_baselines3 does not import."""

    steps: int = 2000
    """timed env steps (one gradient step each)"""
    learning_starts: int = 1000
    """random-action steps before learning (an untimed warm-up call runs these)"""
    warmup_steps: int = 100
    """learning steps in the untimed warm-up call (first CUDA kernels, allocator)"""
    batch_size: int = 256
    """SGD batch"""
    hidden: tuple[int, ...] = (256, 256)
    """actor and critic widths (SB3's default)"""
    device: str = "auto"
    """torch device: auto picks CUDA where there is one, as a user's run would"""


@dataclass
class BenchConfig:
    """One benchmark run on one machine; every ratio is between numbers of this run."""

    sections: tuple[Section, ...] = DEFAULT_SECTIONS
    """sections to run: mjx (env rates, reset/step compile), cpu (mujoco.rollout, CPU twin), sac
    (our training throughput, epoch compile), brax (brax SAC), sb3 (SB3 SAC), memory, solver
    (MjModel.opt variants: speed and accuracy), sac_variants (our SAC with one setting changed at
    a time; only when named), xla_flags (our SAC under XLA flags, a child process each; only
    when named), backend (MJX's JAX and Warp implementations: physics speed and accuracy; only
    when named), backend_train (the env's control steps and our SAC's epoch under each of
    --backend-impls, at the --sac preset's size; only when named), host_train (our SAC's training
    with the envs in CPU MuJoCo against MJX, on the CPU, at each of --host-cores; only when
    named), randomisation (the MJX env at each of --envs with the presets' randomised physics
    and with the model as compiled, side by side; only when named), contacts (the MJX env under
    each of --contact-caps: speed, solver rows and the scripted jump; only when named)"""
    skip: tuple[Section, ...] = ()
    """sections to leave out (applied after --sections)"""
    envs: list[int] = field(default_factory=lambda: [8, 64, 512])
    """batch sizes of the MJX env"""
    steps: int = 20
    """control steps per timed MJX call (one jitted scan)"""
    repeats: int = 3
    """timed calls per measurement (after a warm-up call); the best is reported"""
    cpu_seconds: float = 5.0
    """how long to step the CPU twin env"""
    rollout_steps: int = 50
    """control steps per mujoco.rollout trajectory"""
    rollouts_per_thread: int = 8
    """trajectories per thread in one mujoco.rollout call (the one-thread run gets as many as the
    all-core run, so both do the same work)"""
    threads: int | None = None
    """threads of the all-core mujoco.rollout; None: the cores this process may use"""
    solver_variants: list[str] = field(default_factory=lambda: list(DEFAULT_VARIANTS))
    """solver section: MjModel.opt settings to compare (OPTION=VALUE[,...]; the first is the
    reference of the speed ratios, ``baseline`` the shipped XML)"""
    solver_envs: int = 512
    """solver section: the MJX batch each variant is timed at"""
    sac_variants: list[str] = field(default_factory=lambda: list(DEFAULT_SAC_VARIANTS))
    """sac_variants section: changes to --sac.* (KEY=VALUE[,...]: num_envs, steps_per_epoch,
    updates_per_step, batch_size, hidden=WxW, precision=default/high/highest/bf16; the first
    is the reference of the speed ratios, ``baseline`` the preset unchanged)"""
    # not ``xla_...``: JAX puts every command-line argument that starts with ``--xla`` into its
    # compilation-cache key, so such an option would keep this process's compiled programs
    # from ever being reused by another (the xla_flags section's children, a later run)
    compiler_flag_variants: list[str] = field(default_factory=lambda: list(DEFAULT_XLA_VARIANTS))
    """xla_flags section: XLA flags to add to XLA_FLAGS (names without dashes, joined by ',';
    ``baseline`` adds none; the first is the reference of the speed ratios)"""
    contact_caps: list[str] = field(default_factory=lambda: ["none", "8", "16", "24", "32"])
    """contacts section: EnvConfig.max_contacts values to compare (``none``: every candidate
    contact; the first is the reference of the ratios and of the jump's changes)"""
    contact_envs: int = 512
    """contacts section: the MJX batch each cap is timed at, and that counts the touching
    contacts under random actions"""
    contact_touch_steps: int = 150
    """contacts section: control steps of random actions over which the touching contacts are
    counted (150: one episode)"""
    backend_impls: list[str] = field(default_factory=lambda: list(IMPLS))
    """backend and backend_train sections: MJX implementations to compare (jax, warp; the first
    is the reference of the speed ratios)"""
    backend_envs: int = 512
    """backend section: the batch each implementation is timed at"""
    backend_steps: int = 200
    """backend section: physics steps per timed call (from the push of the scripted jump on)"""
    host_impls: list[str] = field(default_factory=lambda: ["jax", "mujoco"])
    """host_train section: back ends to train with (jax: MJX; mujoco: CPU MuJoCo in threads)"""
    host_cores: list[int] | None = None
    """host_train section: core counts to measure at, each row in a child process pinned to that
    many cores (the env threads and XLA alike); None: 2, and --threads (every core where unset)"""
    host_preset: str = "cpu"
    """host_train section: the train.py preset it trains (the --sac.* overrides apply to it)"""
    host_collect_seconds: float = 3.0
    """host_train section: how long to time CPU MuJoCo's collection alone (no learning)"""
    sac: SacBench = field(default_factory=SacBench)
    sb3: Sb3Bench = field(default_factory=Sb3Bench)
    compile_cache: bool = False
    """use JAX's persistent compilation cache (compile times then measure cache loads)"""
    json: Path | None = None
    """write the results here"""

    def __post_init__(self):
        bad = [i for i in self.backend_impls if i not in IMPLS]
        if bad or not self.backend_impls:
            raise ValueError(f"BenchConfig.backend_impls: {bad or 'none'} given; each must be one "
                             f"of {', '.join(IMPLS)}")

        for name in ("contact_envs", "contact_touch_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"BenchConfig.{name} = {getattr(self, name)}: give at least 1")
        if not self.contact_caps:
            raise ValueError("BenchConfig.contact_caps: give at least one cap (a number or none)")
        for cap in self.contact_caps:
            parse_cap(cap)

    def selected(self) -> tuple[Section, ...]:
        return tuple(s for s in SECTIONS if s in self.sections and s not in self.skip)
