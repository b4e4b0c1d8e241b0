"""Replay a policy deterministically in the CPU MuJoCo twin, on one task or a grid."""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass

import jax
import numpy as np
from scipy import stats

from locust_mjx import constants as C
from locust_mjx.env import features as F
from locust_mjx.env import scene
from locust_mjx.env.config import EnvConfig, InitNoise, PhysicsRanges, saved_env_config
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import GRID_OBSTACLE_X, MAX_LATERAL, FixedTask
from locust_mjx.evaluate.aim import Aim, shift_target, start_yaw
from locust_mjx.evaluate.analysis import meets_target
from locust_mjx.evaluate.metrics import TARGET_MAX_ERROR, JumpMetrics, jump_metrics


@dataclass
class Episode:
    task: FixedTask
    seed: int
    metrics: JumpMetrics
    trajectory: dict  # per control step: t, pos, rpy, stage, energy, obstacle_hit, torso_hit,
    # leg_hit, nonfinite, torque, joint_pos, qpos
    layout: scene.Layout  # the obstacle and target of the episode
    aim_dx: float = 0.0  # m: the aim correction the policy was shown along x (0: none)
    aim_dy: float = 0.0  # m: and across, the start yaw's share included (0: none)

    def to_dict(self) -> dict:
        return {"task": dataclasses.asdict(self.task), "seed": self.seed,
                "aim_dx_m": self.aim_dx, "aim_dy_m": self.aim_dy, **self.metrics.to_dict()}


def env_config_of(policy, physics: PhysicsRanges | None = None) -> EnvConfig:
    """The env config a policy was trained with, at the given fixed ``physics`` (default: the
    model as compiled) and from the reporting starts' noise (``InitNoise``'s defaults): a policy
    trained with randomised physics, or with wider or narrower start noise, is measured on the
    same known conditions as any other."""
    cfg = saved_env_config(policy.env_config)
    return dataclasses.replace(cfg, physics=physics or PhysicsRanges(), noise=InitNoise())


def check_mode(policy, path, mode: str, option: str = "") -> None:
    """Refuse a policy trained on another task than ``mode`` ('jump' or 'walk'), naming its
    ``path`` (and the command-line ``option`` that gave it)."""
    have = saved_env_config(policy.env_config).mode
    if have != mode:
        raise ValueError(f"{option + ' ' if option else ''}{path} was trained on the {have!r} "
                         f"task, not {mode!r}")


def record_episode(twin: CpuLocustEnv, act, task: FixedTask, seed: int,
                   obs_size: int | None = None) -> tuple[dict, dict]:
    """Replay one deterministic episode of ``act`` (observation -> action) in ``twin`` from the
    seed's noisy start: its trajectory (one array per column, a row per control step) and the
    env's ``info`` at the reset (start, target and obstacle). A policy's ``obs_size`` is checked
    against the env's observation before the first step."""
    obs = twin.reset(jax.random.PRNGKey(seed), task.to_task())
    if obs_size is not None and obs.shape[-1] != obs_size:
        from locust_mjx.learn.policy import PolicyError

        raise PolicyError(f"the environment gives observations of size {obs.shape[-1]}, the "
                          f"policy expects {obs_size}")
    info, frame = twin.info, twin.frame
    rows = []
    for step in range(twin.cfg.episode_steps()):
        obs, _, terminated, truncated, m = twin.step(act(obs))
        d = twin.data
        rows.append({"t": (step + 1) * twin.cfg.control_dt, "pos": d.qpos[:3].copy(),
                     "rpy": F.roll_pitch_yaw(d.qpos[3:7], np),
                     "stage": m["stage"], "energy": m["energy"], "obstacle_hit": m["obstacle_hit"],
                     "torso_hit": m["torso_hit"], "leg_hit": m["leg_hit"],
                     "nonfinite": m["nonfinite"],
                     "env_flipped": m["flipped"],
                     # what the motors got: the hold PD's action while a hold lasts
                     "torque": twin.applied * frame.gear,
                     "joint_pos": d.qpos[frame.act_qadr].copy(),
                     "feet": F.touching(d.contact.geom, d.contact.dist, frame,
                                        np)[:len(frame.foot_geoms)],
                     "qpos": d.qpos.copy()})
        if terminated or truncated:
            break
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}, info


def measure(traj: dict, info: dict, task: FixedTask) -> JumpMetrics:
    """The jump's measures of one recorded episode (:func:`record_episode`'s output)."""
    return jump_metrics(traj["t"], traj["pos"], traj["rpy"], traj["stage"], traj["energy"],
                        traj["obstacle_hit"], info["target_pos"], info["start_pos"],
                        float(info["start_pos"][2]), traj["env_flipped"],
                        torso_hit=traj["torso_hit"], leg_hit=traj["leg_hit"],
                        nonfinite=traj["nonfinite"], distance=task.distance)


def run_episode(twin: CpuLocustEnv, policy, task: FixedTask, seed: int,
                aim_dx: float = 0.0, aim_dy: float = 0.0, yaw_gain: float = 0.0,
                yaw_after_hold: bool = False) -> Episode:
    """One deterministic episode; ``aim_dx`` and ``aim_dy`` (m) move the target the policy is
    shown along x and across (an aim correction, :mod:`locust_mjx.evaluate.aim`), and
    ``yaw_gain`` across by ``yaw_gain x start yaw x distance`` more, the start yaw read from the
    episode's first observation, or with ``yaw_after_hold`` from the first one the policy acts
    on (the hold's actions are not the policy's, so what it is shown before does not matter);
    the landing is measured from the real target."""
    shift = []  # (dx, dy), set at the observation the start yaw is read from

    def act(obs):
        if not shift and not (yaw_gain and yaw_after_hold and twin.info["hold_left"] > 0):
            yaw = start_yaw(obs) if yaw_gain else 0.0
            shift.append((aim_dx, aim_dy + yaw_gain * yaw * task.distance))
        dx, dy = shift[0] if shift else (aim_dx, aim_dy)
        return policy(shift_target(obs, dx, dy) if (dx or dy) else obs)

    traj, info = record_episode(twin, act, task, seed, policy.net.obs_size)
    aim_dx, aim_dy = shift[0] if shift else (aim_dx, aim_dy)
    metrics = measure(traj, info, task)
    lay = scene.Layout(box_pos=info["box_pos"], box_half=info["box_half"],
                       target_pos=info["target_pos"], start_z=info["start_pos"][2])
    return Episode(task, seed, metrics, traj, lay, aim_dx, aim_dy)


def grid_tasks(types, distances, heights=(FixedTask.height,), depths=(FixedTask.depth,),
               obstacle_xs=None, laterals=(0.0,)) -> list[FixedTask]:
    """Every combination; a combination that is not a valid task (an obstacle that does not fit
    before the target, say) is skipped, and a grid with none left is refused. ``obstacle_xs``
    None: each type's place in the published layout (``tasks.GRID_OBSTACLE_X``); heights and
    depths default to the grid's one obstacle size."""
    unknown = [k for k in types if k not in scene.TASK_TYPES]
    if unknown:
        raise ValueError(f"unknown task type(s) {unknown}; choose from {scene.TASK_TYPES}")
    # an offset out of range fails every task it is in: name it rather than skip them all
    for y in laterals:
        if not abs(y) <= MAX_LATERAL:
            raise ValueError(f"sideways target offset {y} m is outside +-{MAX_LATERAL} m")
    tasks = []
    for kind, d, h, depth, x, y in itertools.product(types, distances, heights, depths,
                                                     obstacle_xs or (None,), laterals):
        x = GRID_OBSTACLE_X[kind] if x is None else x
        try:
            tasks.append(FixedTask(kind, d, 0.0 if kind == "flat" else h, depth, x, y))
        except ValueError:
            continue
    if not tasks:
        raise ValueError("no valid task in the grid (see the task rules in docs/env.md)")
    return list(dict.fromkeys(tasks))


def check_seeds(seeds: int, first_seed: int) -> None:
    """Refuse a grid of no starts, or one starting at a negative seed, by name."""
    if seeds < 1 or first_seed < 0:
        raise ValueError(f"--seeds {seeds} --first-seed {first_seed}: give at least one seed, the "
                         "first one 0 or more")


def refuse_reporting_seeds(first_seed: int, count: int, who: str) -> None:
    """Stop a fit or a selection that would use the reporting seeds (``C.REPORT_SEEDS``)."""
    mine = range(first_seed, first_seed + count)
    if mine.start < C.REPORT_SEEDS.stop and C.REPORT_SEEDS.start < mine.stop:
        raise ValueError(f"{who}: seeds {mine.start}-{mine.stop - 1} overlap the reporting seeds "
                         f"{C.REPORT_SEEDS.start}-{C.REPORT_SEEDS.stop - 1}, which only eval.py's "
                         "reported tables use: choose seeds outside them")


def run_grid(policy, tasks: list[FixedTask], seeds: int, env_cfg: EnvConfig | None = None,
             aim: Aim | None = None, first_seed: int = 0):
    # every shift first, so that a type the aim lacks stops the grid before its first episode
    shifts = [aim.shift(task) if aim else (0.0, 0.0) for task in tasks]
    twin = CpuLocustEnv(env_cfg or env_config_of(policy))
    yaw_gain, after_hold = (aim.yaw_gain, aim.yaw_after_hold) if aim else (0.0, False)
    return [run_episode(twin, policy, task, seed, dx, dy, yaw_gain, after_hold)
            for task, (dx, dy) in zip(tasks, shifts, strict=True)
            for seed in range(first_seed, first_seed + seeds)]


def mean_interval(values, level: float = 0.95) -> float:
    """Half-width of the Student-t interval of the mean of ``values`` (nan for fewer than 2)."""
    values = np.asarray(values, float)
    if values.size < 2:
        return float("nan")
    t = stats.t.ppf(0.5 + level / 2, values.size - 1)
    return float(t * values.std(ddof=1) / np.sqrt(values.size))


def _count(eps: list[Episode], flag: str) -> int:
    return int(sum(getattr(e.metrics, flag) for e in eps))


def summarize(episodes: list[Episode]) -> list[dict]:
    """Per task (type, distance, obstacle height, depth and position, sideways target offset):
    mean and max landing error, with the 95% interval of the mean; the miss split along x (mean
    overshoot, its spread from one start to the next) and across it (mean sideways miss, its
    spread); the touch-down point's error; success rate, flips, hits (torso and links) and
    diverged episodes."""
    groups: dict[FixedTask, list[Episode]] = {}
    for ep in episodes:
        groups.setdefault(ep.task, []).append(ep)
    rows = []
    for task in sorted(groups, key=dataclasses.astuple):  # kind, distance, height, depth, x, lateral
        eps = groups[task]
        err = np.array([e.metrics.error_cm for e in eps])
        along = np.array([100 * (e.metrics.landing_x - e.metrics.target_x) for e in eps])
        across = np.array([100 * (e.metrics.landing_y - e.metrics.target_y) for e in eps])
        rows.append({"type": task.kind, "distance_m": task.distance, "height_m": task.height,
                     "depth_m": task.depth, "obstacle_x_m": task.obstacle_x,
                     "lateral_m": task.lateral, "episodes": len(eps),
                     "mean_error_cm": float(err.mean()), "max_error_cm": float(err.max()),
                     "mean_error_ci95_cm": mean_interval(err),
                     # of the nominal distance, as the target is stated
                     "mean_error_pct": float(err.mean() / task.distance),
                     # signed, along x: negative where the jumps fall short of the target
                     "mean_overshoot_cm": float(along.mean()), "along_sd_cm": float(along.std()),
                     # signed, across: positive to the robot's left (+y)
                     "lateral_mean_cm": float(across.mean()),
                     "lateral_sd_cm": float(across.std()),
                     "mean_touchdown_error_cm": float(np.nanmean(
                         [e.metrics.touchdown_error_cm for e in eps]))
                     if any(np.isfinite(e.metrics.touchdown_error_cm) for e in eps) else None,
                     "success_rate": float(np.mean([e.metrics.success for e in eps])),
                     "flips": _count(eps, "flipped"), "hits": _count(eps, "obstacle_hit"),
                     "torso_hits": _count(eps, "torso_hit"), "leg_hits": _count(eps, "leg_hit"),
                     "diverged": _count(eps, "diverged")})
    return rows


def misses_bound(flipped, diverged, error_cm: float) -> bool:
    """Whether one landing breaks the accuracy target's per-landing bound: a flip, a divergence
    (no landing) or an error of 3 cm or more (a NaN error counts as more)."""
    return bool(flipped or diverged or not error_cm < 100 * TARGET_MAX_ERROR)


def episode_missed(episode: dict) -> bool:
    """:func:`misses_bound` of one episode of eval.py's ``--json`` (its ``episodes`` entries)."""
    return misses_bound(episode["flipped"], episode["diverged"], episode["error_cm"])


def landings_over(episodes: list[Episode], level: float = 0.95) -> dict:
    """The landings that break the accuracy target's per-landing bound (3 cm, or a flip or a
    divergence, which are no landing): their count among ``episodes``, the rate and its Wilson
    interval. A grid's count of rows at the target hangs on a few such rare misses, so that one
    block of 30 starts finds a different count from the next (docs/results.md); the rate is the
    measure that does not hang on the block."""
    missed = sum(misses_bound(e.metrics.flipped, e.metrics.diverged, e.metrics.error_cm)
                 for e in episodes)
    n = len(episodes)
    if n == 0:
        raise ValueError("landings_over: no episodes")
    low, high = wilson_interval(missed, n, level)
    return {"missed": missed, "episodes": n, "rate": missed / n, "rate_low": low,
            "rate_high": high, "level": level}


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The Wilson interval of the rate ``k`` / ``n``."""
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def report(policy_path, env_cfg: EnvConfig, episodes: list[Episode], aim: Aim | None = None) -> dict:
    """eval.py's ``--json`` report: the replay's settings, the summary, the landings over 3 cm
    and every episode."""
    return {"policy": str(policy_path), "hold_steps": env_cfg.hold_steps,
            "hold_target": env_cfg.hold_target, "physics": dataclasses.asdict(env_cfg.physics),
            "noise": dataclasses.asdict(env_cfg.noise),
            "summary": summarize(episodes), "landings_over": landings_over(episodes),
            "aim": aim.to_json() if aim is not None else None,
            "episodes": [e.to_dict() for e in episodes]}


def grid_line(summary: list[dict], over: dict) -> str:
    """One line under eval.py's table: the rows at the target and the landings over 3 cm."""
    at = sum(meets_target(r) for r in summary)
    return (f"{at} of {len(summary)} rows at the target; {over['missed']} of {over['episodes']} "
            f"landings over {100 * TARGET_MAX_ERROR:.0f} cm or flipped ({100 * over['rate']:.1f}%, "
            f"{100 * over['level']:.0f}% interval {100 * over['rate_low']:.1f}-"
            f"{100 * over['rate_high']:.1f}%)")
