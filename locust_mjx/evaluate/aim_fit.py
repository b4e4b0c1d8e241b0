"""Fitting an aim correction (:mod:`locust_mjx.evaluate.aim`): the shift of the target shown,
per task type and distance, by fixed-point rounds: run noisy episodes with the current shifts,
then move each shift by minus the mean signed miss along x. By default it fits in MJX, the
simulator the policy trained in, so that eval.py ``--aim``, which applies the shifts in CPU
MuJoCo, tests them in a simulator they were not fitted in. ``--simulator cpu`` fits in the CPU
twin itself, on episode seeds from 1000 on, apart from the ones eval.py measures with; that also
removes the part of the bias that comes from the gap between the simulators.

``--across-gain G`` also fits a sideways shift per task. A policy steers sideways less than it
is shown (a shown target 2 cm to the side may move the landing well under 1 cm), so each round
moves that shift by minus the mean sideways miss divided by G, the assumed ratio of landing to
shown movement; along x the ratio is taken as 1.

    python -m locust_mjx.evaluate.aim_fit POLICY_DIR --types over down up \\
        --distances 0.4 0.5 0.6 0.7 --seeds 16 --rounds 3        # writes POLICY_DIR/aim.json

The correction removes a bias; it does not remove the spread of the landings from one noisy
start to the next. That spread is the policy's own, for training to reduce.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from locust_mjx.env.tasks import GRID_OBSTACLE_X, FixedTask
from locust_mjx.evaluate.aim import AIM_NAME, Aim, AimError, shift_target


def fixed_point(measure: Callable[[np.ndarray], np.ndarray], start: np.ndarray,
                rounds: int, gain=1.0, pick: str = "last"):
    """Shifts after ``rounds`` updates ``shift -= measure(shift) / gain``, where ``measure`` gives
    the mean signed miss of each task at those shifts (along x, or (along x, across) per task
    with ``gain`` per axis); also every round's misses (measured before that round's update).
    Where the landing moves ``gain`` times as far as the shown target, one round removes the
    miss; it converges while the true ratio is under twice ``gain``.

    ``pick``: ``last`` returns the shifts after the last update, themselves not measured;
    ``best`` returns, per task, the measured shift of the round with the smallest miss (its
    length, over both axes), so that no returned shift is one the rounds never tried: a
    landing that does not follow the shown target linearly (a flip at a large sideways shift)
    then cannot be extrapolated into. Returns (shifts, misses, picked round per task, 0-based;
    ``rounds`` where the last update was taken)."""
    if pick not in ("last", "best"):
        raise ValueError(f"aim: pick = {pick!r}; choose 'last' or 'best'")
    shift, misses, tried = np.asarray(start, float), [], []
    if np.ndim(gain) and np.shape(gain) != shift.shape[1:]:
        raise ValueError(f"aim: a gain of shape {np.shape(gain)} for shifts of shape "
                         f"{shift.shape}: give one gain, or one per axis")
    for _ in range(rounds):
        miss = np.asarray(measure(shift), float)
        misses.append(miss)
        tried.append(shift)
        shift = shift - miss / gain
    if pick == "last":
        return shift, misses, np.full(len(shift), rounds)
    size = np.abs(np.array(misses)) if shift.ndim == 1 else np.linalg.norm(np.array(misses), axis=2)
    best = np.argmin(size, axis=0)  # (tasks,): the round whose shift missed least
    return np.array(tried)[best, np.arange(len(shift))], misses, best


def mjx_episodes(policy, tasks: Sequence[FixedTask], seeds: int):
    """A jitted ``run(shifts, key)``: :func:`~locust_mjx.evaluate.mjx.episode_ends` of ``policy``
    (deterministic) in MJX on ``seeds`` noisy starts per task, task-major (the seeds of task 0,
    then of task 1, ...), each episode shown its target moved by its row of ``shifts``
    ((along x, across), m; a 1-D ``shifts`` is along x only)."""
    import jax
    import jax.numpy as jnp

    from locust_mjx.env.locust_env import LocustEnv
    from locust_mjx.evaluate import mjx as mjx_eval
    from locust_mjx.evaluate.evaluation import env_config_of

    # MJX's JAX back end whatever the policy trained on: the fit needs no warp-lang, and the
    # judge is CPU MuJoCo anyway
    env = LocustEnv(dataclasses.replace(env_config_of(policy), impl="jax"))
    batch = jax.tree.map(lambda *x: jnp.stack(x), *[t.to_task() for t in tasks for _ in range(seeds)])
    act = jax.vmap(policy.apply, in_axes=(None, 0))
    run = jax.jit(lambda params, shifts, key: mjx_eval.episode_ends(
        env, lambda obs: act(params, shift_target(obs, shifts[:, 0], shifts[:, 1])), batch, key,
        env.cfg.episode_steps()))

    def pairs(shifts):
        shifts = jnp.asarray(shifts, jnp.float32)
        return shifts if shifts.ndim == 2 else jnp.stack([shifts, jnp.zeros_like(shifts)], axis=1)

    return lambda shifts, key: run(policy.params, pairs(shifts), key)


def mjx_miss(policy, tasks: Sequence[FixedTask], seeds: int, key) -> Callable[[np.ndarray], np.ndarray]:
    """``measure`` for :func:`fixed_point`: the mean signed miss of ``seeds`` noisy MJX episodes
    per task (a new draw of starts each call, one compile): along x for a 1-D shift, (along x,
    across) rows for a (tasks, 2) one."""
    import jax
    import jax.numpy as jnp

    run, calls = mjx_episodes(policy, tasks, seeds), itertools.count()

    def measure(shift: np.ndarray) -> np.ndarray:
        out = run(jnp.repeat(jnp.asarray(shift, jnp.float32), seeds, axis=0),
                  jax.random.fold_in(key, next(calls)))
        if np.any(np.asarray(out["nonfinite"]) > 0):
            raise AimError("aim: an MJX episode diverged; its miss would be meaningless")

        def mean(name):
            return np.asarray(out[name]).reshape(len(tasks), seeds).mean(axis=1)

        along = mean("overshoot")
        return along if np.ndim(shift) == 1 else np.stack([along, mean("across")], axis=1)

    return measure


def cpu_miss(policy, tasks: Sequence[FixedTask], seeds: int,
             first_seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """``measure`` for :func:`fixed_point` in the CPU MuJoCo twin: eval.py's episodes, on seeds
    ``first_seed`` onwards, ``seeds`` new ones per call (keep them apart from eval.py's 0, 1, ...,
    which then measure the fit on starts it has not seen)."""
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.evaluate import evaluation

    twin, calls = CpuLocustEnv(evaluation.env_config_of(policy)), itertools.count()

    def miss(task, shift, seed):
        along_only = np.ndim(shift) == 0
        dx, dy = (shift, 0.0) if along_only else shift
        m = evaluation.run_episode(twin, policy, task, seed, float(dx), float(dy)).metrics
        out = np.array([m.landing_x - m.target_x, m.landing_y - m.target_y])
        if not np.all(np.isfinite(out)):
            raise AimError(f"aim: the CPU episode of {task} with seed {seed} diverged")
        return out[0] if along_only else out

    def measure(shift: np.ndarray) -> np.ndarray:
        start = first_seed + next(calls) * seeds
        return np.array([np.mean([miss(t, dx, start + k) for k in range(seeds)], axis=0)
                         for t, dx in zip(tasks, shift, strict=True)])

    return measure


def cpu_yaw_slope(policy, aim: Aim, tasks: Sequence[FixedTask], seeds: int,
                  first_seed: int, after_hold: bool = False) -> Callable[[np.ndarray], np.ndarray]:
    """``measure`` for :func:`fixed_point` of a yaw gain (a 1-element array): with ``aim``'s
    shifts and that gain, ``seeds`` new CPU episodes per task from ``first_seed`` on, and the
    share of a turned start's heading still uncorrected in their sideways misses
    (:func:`~locust_mjx.evaluate.spread.spread`'s ``yaw_gain``); ``after_hold``: the start yaw
    where the policy first acts, for both."""
    from locust_mjx.env.cpu_env import CpuLocustEnv
    from locust_mjx.evaluate import evaluation, spread

    cfg = evaluation.env_config_of(policy)
    twin, calls = CpuLocustEnv(cfg), itertools.count()

    def measure(gain: np.ndarray) -> np.ndarray:
        start = first_seed + next(calls) * seeds
        episodes = []
        for task in tasks:
            dx, dy = aim.shift(task)
            for seed in range(start, start + seeds):
                ep = evaluation.run_episode(twin, policy, task, seed, dx, dy, float(gain[0]),
                                            yaw_after_hold=after_hold)
                if not np.isfinite(ep.metrics.landing_y):
                    raise AimError(f"aim: the CPU episode of {task} with seed {seed} diverged")
                episodes.append(ep.to_dict())
        yaws = spread.start_yaws(range(start, start + seeds), cfg, after_hold=after_hold)
        return np.array([spread.spread(episodes, yaws).yaw_gain])

    return measure


SIMULATORS = ("mjx", "cpu")


def fit(policy, kinds: Sequence[str], distances: Sequence[float], seeds: int, rounds: int,
        seed: int = 0, simulator: str = "mjx", across_gain: float | None = None,
        pick: str = "last", yaw_rounds: int = 0, yaw_share: float | None = None,
        yaw_after_hold: bool = False) -> Aim:
    """Fit the shifts of ``policy`` on every (kind, distance), default obstacle, in MJX (``seed``
    keys its noise) or in the CPU twin (``seed`` is the first episode seed); with
    ``across_gain``, the sideways shifts too, each round dividing the sideways miss by it;
    ``pick`` as in :func:`fixed_point`. ``yaw_rounds`` (CPU, with ``across_gain``) then fits
    the start yaw's gain with those shifts, on the next seeds, by rounds of
    :func:`cpu_yaw_slope` divided by ``yaw_share`` (default: ``across_gain``), the share of a
    yaw-dependent sideways shift that the landing is taken to follow; ``yaw_after_hold``: the
    start yaw read where the policy first acts, after the hold."""
    if seeds < 2 or rounds < 1 or yaw_rounds < 0:
        raise ValueError(f"aim: seeds = {seeds} must be >= 2, rounds = {rounds} >= 1 and "
                         f"yaw_rounds = {yaw_rounds} >= 0")
    if simulator not in SIMULATORS:
        raise ValueError(f"aim: simulator {simulator!r}; choose from {SIMULATORS}")
    if across_gain is not None and not 0.0 < across_gain <= 1.0:
        raise ValueError(f"aim: across_gain = {across_gain} must be in (0, 1]: the share of a "
                         "sideways shift of the shown target that the landing follows")
    yaw_share = across_gain if yaw_share is None else yaw_share
    if yaw_share is not None and not 0.0 < yaw_share <= 1.0:
        raise ValueError(f"aim: yaw_share = {yaw_share} must be in (0, 1]")
    if yaw_rounds and (simulator != "cpu" or across_gain is None):
        raise ValueError("aim: --yaw-rounds fits in the CPU twin, beside the sideways shifts: "
                         "give --simulator cpu and --across-gain")
    if yaw_after_hold and not yaw_rounds:
        raise ValueError("aim: --yaw-after-hold says where --yaw-rounds read the start's yaw: "
                         "give --yaw-rounds too")
    ds = sorted(set(distances))
    tasks = [FixedTask(k, d, obstacle_x=GRID_OBSTACLE_X[k]) for k in kinds for d in ds]
    if simulator == "mjx":
        import jax

        measure = mjx_miss(policy, tasks, seeds, jax.random.PRNGKey(seed))
    else:
        from locust_mjx.evaluate import evaluation

        evaluation.refuse_reporting_seeds(seed, seeds * (rounds + yaw_rounds), "aim")
        measure = cpu_miss(policy, tasks, seeds, seed)
    if across_gain is None:
        shift, misses, picked = fixed_point(measure, np.zeros(len(tasks)), rounds, pick=pick)
        along, side = shift, None
    else:
        shift, misses, picked = fixed_point(measure, np.zeros((len(tasks), 2)), rounds,
                                            gain=np.array([1.0, across_gain]), pick=pick)
        along, side = shift[:, 0], shift[:, 1]
    default = FixedTask()
    fitted = {"simulator": simulator, "seed": seed, "seeds": seeds, "rounds": rounds,
              "miss_m_per_round": [(m if m.ndim == 1 else m[:, 0]).tolist() for m in misses],
              "tasks": [[t.kind, t.distance] for t in tasks],
              "obstacle": {"height_m": default.height, "depth_m": default.depth,
                           "obstacle_x_m": default.obstacle_x}}
    if pick == "best":  # the round (1-based) whose measured shift each task keeps
        fitted |= {"pick": pick, "picked_round": [int(r) + 1 for r in picked]}
    if side is not None:
        fitted |= {"across_gain": across_gain,
                   "across_miss_m_per_round": [m[:, 1].tolist() for m in misses]}

    def per_kind(values):
        table = np.asarray(values).reshape(len(kinds), len(ds))
        return {k: tuple(float(x) for x in table[i]) for i, k in enumerate(kinds)}

    aim = Aim({k: tuple(ds) for k in kinds}, per_kind(along), fitted,
              per_kind(side) if side is not None else {})
    if not yaw_rounds:
        return aim
    measure = cpu_yaw_slope(policy, aim, tasks, seeds, seed + seeds * rounds, yaw_after_hold)
    gain, slopes, picked = fixed_point(measure, np.zeros(1), yaw_rounds, gain=yaw_share,
                                       pick=pick)
    fitted = {**fitted, "yaw_rounds": yaw_rounds, "yaw_share": yaw_share,
              "yaw_slope_per_round": [float(k[0]) for k in slopes],
              "yaw_gain_round": int(picked[0]) + 1}
    return dataclasses.replace(aim, fitted=fitted, yaw_gain=float(gain[0]),
                               yaw_after_hold=yaw_after_hold)


def print_fit(aim: Aim) -> None:
    """The fitted shifts and every round's misses, as a markdown table (across where fitted)."""
    along = np.array(aim.fitted["miss_m_per_round"]) * 100
    side = np.array(aim.fitted.get("across_miss_m_per_round", np.zeros_like(along))) * 100
    rounds = range(len(along))
    across = bool(aim.across)
    picked = aim.fitted.get("picked_round")  # with --pick best: the round kept, marked *
    head = ["task", "shift"] + [f"miss, round {i + 1}" for i in rounds]
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for i, (kind, d) in enumerate(aim.fitted["tasks"]):
        dx, dy = aim.shift(FixedTask(kind, d))
        cells = [f"{kind} {100 * d:.0f} cm", f"{100 * dx:+.2f} cm"
                 + (f", {100 * dy:+.2f} cm across" if across else "")]
        cells += [f"{along[r, i]:+.2f} cm" + (f", {side[r, i]:+.2f} cm" if across else "")
                  + (" *" if picked and picked[i] == r + 1 else "") for r in rounds]
        print("| " + " | ".join(cells) + " |")
    slopes = aim.fitted.get("yaw_slope_per_round")
    if slopes:
        print(f"start yaw: gain {aim.yaw_gain:+.3f} (a sideways shift of gain x yaw x distance); "
              "the uncorrected share of the yaw, round by round: "
              + ", ".join(f"{k:+.3f}" for k in slopes))


def main(argv: list[str] | None = None) -> int:
    import argparse

    from locust_mjx.core.cli_help import command_name
    from locust_mjx.core.runtime import configure_cpu_runtime

    top = argparse.ArgumentParser(prog=command_name(sys.argv[0]), description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("policy", type=Path, help="an exported policy directory")
    top.add_argument("--types", nargs="+", default=["over", "down", "up"])
    top.add_argument("--distances", nargs="+", type=float, default=[0.4, 0.5, 0.6, 0.7])
    top.add_argument("--seeds", type=int, default=16, help="episodes per task and round")
    top.add_argument("--rounds", type=int, default=3)
    top.add_argument("--simulator", choices=SIMULATORS, default="mjx",
                     help="where to fit: MJX, as trained, or the CPU twin that eval.py replays in")
    top.add_argument("--seed", type=int, default=None,
                     help="mjx: the key of the initial-state noise (default 0); cpu: the first "
                          "episode seed (default 1000, apart from eval.py's 0, 1, ...)")
    top.add_argument("--out", type=Path, default=None,
                     help="where to write (default: aim.json beside the exported policy)")
    top.add_argument("--overwrite", action="store_true", help="replace an existing aim file")
    top.add_argument("--across-gain", type=float, default=None,
                     help="also fit a sideways shift, taking the landing to follow this share "
                          "of a sideways move of the shown target (0 < G <= 1; default: along "
                          "x only)")
    top.add_argument("--yaw-rounds", type=int, default=0,
                     help="then fit a sideways shift in proportion to the start's yaw x "
                          "distance, in this many more rounds (--simulator cpu, with "
                          "--across-gain; default 0: none)")
    top.add_argument("--yaw-share", type=float, default=None,
                     help="the share of a yaw-dependent sideways shift that the landing is "
                          "taken to follow (0 < S <= 1; default: --across-gain)")
    top.add_argument("--yaw-after-hold", action="store_true",
                     help="read the start's yaw where the policy first acts, after its hold "
                          "(which turns the start too), instead of at the reset")
    top.add_argument("--pick", choices=("last", "best"), default="last",
                     help="last: the shifts after the last round's update (not measured); best: "
                          "per task, the measured round's shift that missed least")
    args = top.parse_args(argv)
    configure_cpu_runtime()
    from locust_mjx.learn.policy import Policy, PolicyError

    try:
        policy = Policy(args.policy)
        # a run directory's aim goes beside its exported policy, where eval.py --aim reads it
        out = args.out or policy.directory / AIM_NAME
        if out.is_dir():
            raise AimError(f"aim: --out {out} is a directory; name a file")
        if out.exists() and not args.overwrite:
            print(f"aim: {out} exists; pass --overwrite to replace it", file=sys.stderr)
            return 2
        seed = args.seed if args.seed is not None else (0 if args.simulator == "mjx" else 1000)
        aim = fit(policy, args.types, args.distances, args.seeds, args.rounds, seed,
                  args.simulator, across_gain=args.across_gain, pick=args.pick,
                  yaw_rounds=args.yaw_rounds, yaw_share=args.yaw_share,
                  yaw_after_hold=args.yaw_after_hold)
    except (PolicyError, ValueError) as err:
        print(err if str(err).startswith("aim:") else f"aim: {err}", file=sys.stderr)
        return 2
    print_fit(aim)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(aim.to_json(), indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
