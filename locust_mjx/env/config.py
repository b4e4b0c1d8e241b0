"""Typed configuration of the environment (training configs join it in their own issue).

Every field has a docstring; ``validate`` raises an error that names a bad value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from locust_mjx.constants import HOLD_TARGETS, MJX_IMPLS, TARGET_FRAMES
from locust_mjx.core.serialize import from_json
from locust_mjx.env.tasks import FixedTask, TaskRanges

CPU_IMPL = "mujoco"  # CPU MuJoCo in threads (locust_mjx.env.host_env): EnvConfig.impl's non-MJX back end
AUTO_IMPL = "auto"  # the cpu presets': CPU MuJoCo on a machine without an accelerator, else MJX
ENV_IMPLS = (*MJX_IMPLS, CPU_IMPL, AUTO_IMPL)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms; each weighted term is logged as ``reward/<name>``."""

    track: float = 1.0
    """(a) target tracking, every stage: exp(-horizontal distance / ``track_scale``)"""
    cooperation: float = 0.5
    """(b) take-off: penalty on the mismatch of fore- and hind-limb joint rates"""
    posture: float = 0.05
    """(c) every stage: penalty on squared roll, pitch and yaw rates (rad/s)^2 / 100"""
    recontract: float = 0.5
    """(d) soaring and landing, above ``recontract_height``: penalty on hind extension"""
    settle: float = 50.0
    """terminal: bonus on settling upright, times exp(-landing error / ``settle_scale``)"""
    landing: float = 0.0
    """landing, per step: exp(-landing error / ``settle_scale``), the settle bonus's 3 cm scale
    on every step after touch-down rather than once on coming to rest"""
    traction: float = 0.0
    """take-off, per step: penalty on the feet's net horizontal ground force beyond
    ``traction_mu`` times their vertical force, in body weights, the mean over the step's
    physics substeps: a push that a floor of that friction could not hold (MJX's 'jax' back
    end and the CPU twin; docs/robustness.md)"""
    bearing: float = 0.0
    """soaring, per step: exp(-across / ``settle_scale``) - 1, ``across`` the distance by which
    the torso's horizontal flight line (its position and horizontal velocity) passes beside
    the target (1 m at most, and 1 m for a velocity that does not head toward it): the sideways
    miss a ballistic flight is committed to, credited from its first step in the air"""
    flip: float = 20.0
    """terminal: penalty on flipping over"""
    hit: float = 1.0
    """per step: penalty on a step in which the torso or a link hit the obstacle or a
    platform's side (any physics substep)"""
    energy: float = 0.0
    """per step: penalty per joule of actuator work (used by the walking task)"""
    flight: float = 0.0
    """per step: penalty while no foot touches the ground (the walking task: no jumping)"""
    progress: float = 0.0
    """per step: reward per metre of progress toward the target (uncapped; the walking task
    used it before ``pace``)"""
    pace: float = 0.0
    """walking, per step: progress toward the target over what ``walk_speed`` covers in one
    step, clipped to [-1, 1], so that going faster than a walk (a tumble, a lunge) earns no more"""
    upright: float = 0.0
    """walking, per step: -(1 - z of the torso's up vector): 0 level, -0.13 at 30 degrees of tilt"""
    body_height: float = 0.0
    """walking, per step: exp(-(torso height - standing height)^2 / ``height_scale``^2) - 1, in
    [-1, 0]: the body carried at its standing height, neither crouched onto its belly nor raised
    in a hop"""
    stride: float = 0.0
    """walking, per step: each foot's touch-down after a swing (credit 0 for an air time under
    ``min_swing_s``, rising to 1 at ``full_swing_s``), counted only while another foot held the
    body up the step before (no hop landings), times the step's ``pace`` clipped to [0, 1]
    (no stepping in place)"""


SIM_TERMS = ("cooperation", "posture", "recontract")
# the walking task's own terms: logged, and added to the reward, only with EnvConfig.mode 'walk'
WALK_TERMS = ("pace", "upright", "body_height", "stride")


@dataclass(frozen=True)
class InitNoise:
    """Uniform noise on the initial state, each a half-width."""

    joint: float = 0.05
    """forelimb joint angles (rad); the hind six-bar starts assembled at its crouch"""
    position: float = 0.01
    """torso x and y (m)"""
    yaw: float = 0.05
    """torso heading (rad)"""
    tilt: float = 0.02
    """torso roll and pitch (rad)"""
    lin_vel: float = 0.05
    """torso linear velocity (m/s)"""
    ang_vel: float = 0.1
    """torso angular velocity (rad/s)"""
    joint_vel: float = 0.1
    """forelimb joint velocities (rad/s)"""


@dataclass(frozen=True)
class PhysicsRanges:
    """Per-episode domain randomisation of the robot's physics: each factor is drawn uniformly
    from its (low, high) range when an episode starts, on device in MJX and the same way in the
    CPU twin (:mod:`locust_mjx.env.physics`). Equal ends fix the factor; every field at its default
    is the model as compiled (docs/robustness.md)."""

    mass_scale: tuple[float, float] = (1.0, 1.0)
    """factor on the mass and rotational inertia of every robot body"""
    friction: tuple[float, float] = (0.9, 0.9)
    """sliding friction of every geom that collides: the feet, torso, links, floor, obstacles
    and platforms (the model's is 0.9, its links' 1.0; a contact takes the larger of its two
    geoms', so all are set alike)"""
    motor_scale: tuple[float, float] = (1.0, 1.0)
    """factor on every motor's torque per unit action (its gear)"""
    damping_scale: tuple[float, float] = (1.0, 1.0)
    """factor on the damping of the 9 motor joints (the passive joints' tiny damping and
    armature keep the light links stable and stay as compiled)"""
    armature_scale: tuple[float, float] = (1.0, 1.0)
    """factor on the armature (reflected rotor inertia) of the 9 motor joints"""
    latency_steps: tuple[int, int] = (0, 0)
    """control steps between the policy's action and the motors, drawn from low..high (1 step
    is ``control_dt``, 10 ms); the motors get 0 until the first delayed action arrives"""

    def __post_init__(self):
        for name in ("mass_scale", "friction", "motor_scale", "damping_scale", "armature_scale"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi or not math.isfinite(hi):
                raise ValueError(f"PhysicsRanges.{name} = {(lo, hi)} must satisfy 0 < low <= high")
        lo, hi = self.latency_steps
        if not 0 <= lo <= hi <= 1:
            raise ValueError(f"PhysicsRanges.latency_steps = {(lo, hi)} must satisfy "
                             "0 <= low <= high <= 1 (control steps)")

    def is_nominal(self) -> bool:
        return self == PhysicsRanges()

    @classmethod
    def fixed(cls, **values) -> PhysicsRanges:
        """Each named factor fixed at its value (both ends equal), the others as compiled."""
        return cls(**{name: (v, v) for name, v in values.items()})


# the training presets' randomisation: what a real build may differ by (docs/robustness.md)
TRAIN_PHYSICS = PhysicsRanges(mass_scale=(0.85, 1.15), friction=(0.5, 1.4),
                              motor_scale=(0.9, 1.1), damping_scale=(0.8, 1.2),
                              armature_scale=(0.8, 1.2), latency_steps=(0, 1))


@dataclass(frozen=True)
class EnvConfig:
    """The jumping (or walking) environment."""

    mode: str = "jump"
    """``jump`` or ``walk`` (flat ground, no flight, energy penalised)"""
    sim: bool = True
    """the stage incentive mechanism; False gives JCA* (tracking and terminal terms only)"""
    control_dt: float = 0.01
    """seconds per action; physics substeps = control_dt / model timestep (1 ms)"""
    episode_seconds: float = 1.5
    """time limit (a truncation, not a termination)"""
    tasks: TaskRanges = field(default_factory=TaskRanges)
    """what episodes are sampled from"""
    fixed_task: FixedTask | None = None
    """when set, every episode uses this task (evaluation)"""
    noise: InitNoise = field(default_factory=InitNoise)
    """initial-state noise"""
    physics: PhysicsRanges = field(default_factory=PhysicsRanges)
    """per-episode randomisation of mass, friction, motor strength, damping, armature and
    latency (default: none, the model as compiled; the training presets use TRAIN_PHYSICS)"""
    weights: RewardWeights = field(default_factory=RewardWeights)
    """reward weights"""
    track_scale: float = 0.2
    """m: length scale of the tracking reward"""
    settle_scale: float = 0.03
    """m: length scale of the settle bonus"""
    recontract_height: float = 0.12
    """m above the start surface where re-contraction is asked for"""
    fore_rate_scale: float = 10.0
    """rad/s that count as 'full rate' for the forelimbs in the cooperation term"""
    hind_rate_scale: float = 20.0
    """rad/s that count as 'full rate' for the femur in the cooperation term"""
    traction_mu: float = 0.5
    """the friction coefficient whose cone the traction term asks the take-off's push to stay
    inside (the low end of the training presets' friction range)"""
    flip_up_z: float = 0.2
    """terminate when the torso's up vector has a z component below this"""
    settle_speed: float = 0.05
    """m/s: after landing, slower than this (and < 10x in rad/s) counts as still"""
    settle_steps: int = 10
    """control steps still in a row that end the episode as settled"""
    hold_steps: int = 0
    """control steps at the start of each episode in which the hold PD (toward the home
    crouch) drives the joints instead of the policy, so that the noisy start comes down onto
    its feet before the policy acts; the observation's stage slots are all 0 meanwhile
    (0: the policy acts from the first step, as every policy trained before this field)"""
    hold_target: str = "home"
    """where the hold PD drives the actuated joints: 'home', the home crouch (every policy
    trained before this field); 'start', the start's own noisy angles, so that the stance holds
    still instead of moving under planted feet. Driving noisy joints home turns the body: in
    CPU MuJoCo, over seeds 10000-10059, the 20-step hold turns it by 1.07 degrees (sd; up to
    3.6) toward home and by 0.31 (up to 0.84) holding the start's angles, and the starts left
    turned 3 degrees or more are the ones that miss most (docs/eval.md, "Where the landings
    scatter"); but a push from the noisy crouch it leaves is far less repeatable (docs/env.md)"""
    target_frame: str = "world"
    """frame of the observation's target and obstacle vectors: 'world' (every policy trained
    before this field), or 'heading', turned about z into the torso's heading, so that a start
    that settles turned by a few degrees reads as a target off to the side (docs/results.md, "A
    third set of starts")"""
    walk_speed: float = 0.15
    """m/s: the walking pace at which the ``pace`` term is full (walking)"""
    height_scale: float = 0.02
    """m: length scale of the ``body_height`` term (walking)"""
    min_swing_s: float = 0.04
    """s: a foot's air time below this earns no ``stride`` credit at its touch-down, so that
    contact flicker is not a step (walking)"""
    full_swing_s: float = 0.12
    """s: a foot's air time that earns the full ``stride`` credit (walking)"""
    bounds: tuple[float, float, float] = (-0.3, 1.6, 0.6)
    """out of bounds: x below bounds[0] or above bounds[1], or |y| above bounds[2] (m)"""
    impl: str = "jax"
    """physics back end of the training envs: 'jax' (MJX's JAX), 'warp' (MJX's Warp kernels, for
    NVIDIA GPUs; needs warp-lang; docs/performance.md has the measured ratio), 'mujoco' (CPU
    MuJoCo stepped in threads, for a machine without an accelerator; the off-policy learners sac,
    jca-star and ddpg), or 'auto' (the cpu presets: 'mujoco' where JAX sees only the CPU and the
    learner is off-policy, else 'jax'; a run's config.json records the one chosen). The CPU twin
    ignores it, and an MJX env made from a 'mujoco' or 'auto' config steps MJX's JAX"""
    max_contacts: int | None = 24
    """MJX's JAX back end: of the scene's 112 candidate contacts (every robot geom against the
    floor and the obstacle), keep the ``max_contacts`` deepest at each physics step for the
    solver (MJX's ``max_contact_points``); None keeps all 112. Only touching contacts push, and
    the policies replayed in CPU MuJoCo touch with at most 16-18 at once (docs/robot.md,
    "Contacts"), so the cap changes nothing while fewer touch, and shrinks the constraint
    solver from 471 rows to 119. Warp's broadphase and CPU MuJoCo find the touching contacts
    themselves and ignore it (runs written before this field read as None: all 112)"""

    def __post_init__(self):
        if self.mode not in ("jump", "walk"):
            raise ValueError(f"EnvConfig.mode = {self.mode!r}: choose 'jump' or 'walk'")
        if self.hold_target not in HOLD_TARGETS:
            raise ValueError(f"EnvConfig.hold_target = {self.hold_target!r}: choose one of "
                             f"{HOLD_TARGETS}")
        if self.target_frame not in TARGET_FRAMES:
            raise ValueError(f"EnvConfig.target_frame = {self.target_frame!r}: choose one of "
                             f"{TARGET_FRAMES}")
        if self.impl not in ENV_IMPLS:
            raise ValueError(f"EnvConfig.impl = {self.impl!r}: choose one of {ENV_IMPLS}")
        if self.max_contacts is not None and (isinstance(self.max_contacts, bool)
                                              or not isinstance(self.max_contacts, int)
                                              or self.max_contacts < 1):
            raise ValueError(f"EnvConfig.max_contacts = {self.max_contacts!r}: give a whole "
                             "number >= 1, or None to keep every candidate contact")
        if self.weights.traction != 0 and self.impl != "jax":
            raise ValueError(f"RewardWeights.traction reads the feet's contact forces at every "
                             f"physics substep, which impl={self.impl!r} does not yet: pass "
                             "--env.impl jax, or --env.weights.traction 0")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"EnvConfig.{f.name} = {value} is not finite")
        for name in ("control_dt", "episode_seconds", "track_scale", "settle_scale",
                     "fore_rate_scale", "hind_rate_scale", "settle_speed", "walk_speed",
                     "height_scale", "traction_mu"):
            if getattr(self, name) <= 0:
                raise ValueError(f"EnvConfig.{name} = {getattr(self, name)} must be positive")
        if not 0 <= self.min_swing_s < self.full_swing_s:
            raise ValueError(f"EnvConfig.min_swing_s = {self.min_swing_s} and full_swing_s = "
                             f"{self.full_swing_s} must satisfy 0 <= min_swing_s < full_swing_s")
        if self.mode != "walk":
            for name in WALK_TERMS:
                if getattr(self.weights, name) != 0:
                    raise ValueError(f"RewardWeights.{name} = {getattr(self.weights, name)} is a "
                                     "walking term: set EnvConfig.mode = 'walk', or the weight to 0")
        if self.settle_steps < 1:
            raise ValueError(f"EnvConfig.settle_steps = {self.settle_steps} must be >= 1")
        if not 0 <= self.hold_steps < self.episode_steps():
            raise ValueError(f"EnvConfig.hold_steps = {self.hold_steps} must lie in "
                             f"[0, {self.episode_steps()}) (the episode's control steps)")
        if not -1.0 <= self.flip_up_z < 1.0:
            raise ValueError(f"EnvConfig.flip_up_z = {self.flip_up_z} must lie in [-1, 1)")
        for f in fields(self.weights):
            if not math.isfinite(getattr(self.weights, f.name)):
                raise ValueError(f"RewardWeights.{f.name} = {getattr(self.weights, f.name)} is not finite")
        for f in fields(self.noise):
            if getattr(self.noise, f.name) < 0:
                raise ValueError(f"InitNoise.{f.name} = {getattr(self.noise, f.name)} must be >= 0")

    def episode_steps(self) -> int:
        return int(round(self.episode_seconds / self.control_dt))


# The walking task's weights (docs/walking.md says why each): pace, not tracking or uncapped
# progress, pulls toward the target, so that arriving sooner than a walk does pays nothing; the
# jump's take-off terms are off (cooperation asks the forelimbs to move with the femur); the
# posture terms are penalties that are 0 when walking well, and the flip's penalty outweighs
# both what a tumble could gain and what lying on the belly costs over the discount's horizon
# (about 0.9 a step, 90 at 0.99), so that ending an episode by a flip never pays
WALK_WEIGHTS = RewardWeights(track=0.0, cooperation=0.0, recontract=0.0, settle=50.0, flip=100.0,
                             energy=2.0, flight=1.0, progress=0.0, pace=1.0, upright=2.0,
                             body_height=1.0, stride=1.0)


def walk_config(**overrides) -> EnvConfig:
    """The walking task (docs/walking.md): flat ground, 8 s episodes after a 20-step hold, the
    target in the heading frame, a tilt past 60 degrees ends the episode as a flip, and the
    walking reward (``WALK_WEIGHTS``)."""
    base = dict(mode="walk", episode_seconds=8.0, tasks=TaskRanges(types=("flat",)),
                weights=WALK_WEIGHTS, hold_steps=20, target_frame="heading", flip_up_z=0.5)
    base.update(overrides)
    return EnvConfig(**base)


# the fields a saved env config (a run's config.json, an exported policy's policy.json) lacks
# when it was written before them, and what its run had instead: MJX solved every contact
LEGACY_FIELDS = {"max_contacts": None}


def saved_env_config(data: dict) -> EnvConfig:
    """The EnvConfig a run or policy saved, read as it trained (:data:`LEGACY_FIELDS`)."""
    return from_json(EnvConfig, {**LEGACY_FIELDS, **data})
