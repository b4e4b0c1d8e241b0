"""How much of a policy's landing scatter its initial state predicts, in CPU MuJoCo.

The initial state is the one the policy first acts on: the noisy reset, or, for a policy trained
with a hold (EnvConfig.hold_steps), the state at the hold's end.

Runs eval.py's episodes (optionally with an aim correction) on two disjoint sets of seeds, fits a
ridge regression of each task-centred miss (along x, across) on the task-centred initial state
(the start's x, y offset, the attitude, velocities, joint angles and speeds, each also times the
target distance, so that a sensitivity may grow with it) over the first set, and reports the
share of the second set's variance it explains (R^2 on unseen starts), with the slope of the
sideways miss on distance x initial yaw (1 = the initial heading error is kept, 0 = corrected),
the fit of the along-x miss on distance x squared initial yaw (a turned start, either way,
jumping short: a dependence no linear map captures) with its R^2 on the unseen starts, and each
test start's initial yaw with its misses.
The episodes are deterministic, so each landing is a function of its initial state; a high R^2
would mean a correction computed linearly from that state could remove the scatter, a low one
that it cannot (the landing depends on the start in a way no linear map captures).

    python tools/miss_scatter.py results/gpu_all/policy --aim-file results/gpu_all/aim_cpu.json \\
        --fit-seeds 1000 40 --test-seeds 2000 20
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np

from locust_mjx.core.runtime import configure_cpu_runtime
from locust_mjx.env import features as F
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import evaluation
from locust_mjx.evaluate.aim import Aim
from locust_mjx.learn.policy import Policy

OBS_HEAD = ("position", "quat", "lin_vel", "ang_vel", "joint_pos", "joint_vel")
N_OBS_HEAD = sum(size for name, size, _ in F.OBS_SLOTS if name in OBS_HEAD)
assert [name for name, _, _ in F.OBS_SLOTS[:len(OBS_HEAD)]] == list(OBS_HEAD)  # the obs's head
# the observation's position is torso - start, 0 at the reset: the start's own noisy x, y
# (from the start point of the scene) follow the head
N_STATE = N_OBS_HEAD + 2


def initial_state(twin: CpuLocustEnv, task: FixedTask, seed: int) -> np.ndarray:
    """The state the policy first acts on: after the reset, and after the env's hold where it
    has one (the hold PD drives the joints then, whatever the action, and the noisy start
    settles, turning the body by a few degrees on some starts: docs/results.md)."""
    obs = twin.reset(jax.random.PRNGKey(seed), task.to_task())
    for _ in range(twin.cfg.hold_steps):
        obs, *_ = twin.step(np.zeros(twin.model.nu))
    obs = np.asarray(obs)
    return np.concatenate([obs[:N_OBS_HEAD], np.asarray(twin.info["start_pos"])[:2]])


def episodes(policy, aim, tasks, first: int, count: int):
    """Per task: initial states (count, N_STATE) and misses along x and y (count, 2), m."""
    twin = CpuLocustEnv(evaluation.env_config_of(policy))
    out = []
    for task in tasks:
        dx, dy = aim.shift(task) if aim is not None else (0.0, 0.0)
        states, misses = [], []
        for seed in range(first, first + count):
            states.append(initial_state(twin, task, seed))  # run_episode resets to the same state
            m = evaluation.run_episode(twin, policy, task, seed, dx, dy).metrics
            if not (np.isfinite(m.landing_x) and np.isfinite(m.landing_y)):
                raise SystemExit(f"miss_scatter: the episode of {task} with seed {seed} diverged")
            misses.append([m.landing_x - m.target_x, m.landing_y - m.target_y])
        out.append((np.array(states), np.array(misses)))
    return out


def centred(per_task, distances):
    """Stack the tasks, each centred on its own mean (the bias is the aim's, not the scatter's);
    the inputs are the state and the state times the task's distance."""
    xs = np.concatenate([np.hstack([s - s.mean(0), d * (s - s.mean(0))])
                         for (s, _), d in zip(per_task, distances, strict=True)])
    ys = np.concatenate([m - m.mean(0) for _, m in per_task])
    return xs, ys


def ridge_r2(fit, test, distances, lam: float) -> np.ndarray:
    """R^2 on ``test`` of a ridge fit on ``fit`` (standardised inputs), per miss component."""
    (xf, yf), (xt, yt) = centred(fit, distances), centred(test, distances)
    sd = xf.std(0)
    keep = sd > 1e-9  # slots that never vary (torso - start, 0 at a reset without a hold) carry nothing
    zf, zt = xf[:, keep] / sd[keep], xt[:, keep] / sd[keep]
    w = np.linalg.solve(zf.T @ zf + lam * np.eye(zf.shape[1]), zf.T @ yf)
    return 1 - ((yt - zt @ w) ** 2).sum(0) / (yt ** 2).sum(0)


def _yaw(states) -> np.ndarray:
    """The initial yaw (rad) of each start, from its observed quaternion."""
    start = F.slot_start("quat")
    return F.roll_pitch_yaw(states[:, start:start + 4], np)[:, 2]


def _turns(per_task, tasks):
    """Per task: its distance, each start's turn (initial yaw from the task's mean, rad) and
    its task-centred misses (m). The turn is taken from the mean, not 0: the settle gives every
    start a common yaw (about +0.8 degrees on the shipped policy), as the aim absorbs a common
    miss."""
    for task, (states, misses) in zip(tasks, per_task, strict=True):
        yaw = _yaw(states)
        yield task.distance, yaw - yaw.mean(), misses - misses.mean(0)


def yaw_slope(per_task, tasks) -> tuple[float, float]:
    """Least-squares slope of the sideways miss on distance x initial yaw, and the standard
    deviation of the initial yaw (rad)."""
    lever, side, yaws = [], [], []
    for distance, turn, misses in _turns(per_task, tasks):
        lever.append(distance * turn)
        side.append(misses[:, 1])
        yaws.append(turn)
    lever, side = np.concatenate(lever), np.concatenate(side)
    return float(lever @ side / (lever @ lever)), float(np.concatenate(yaws).std())


def _turn_lever(per_task, tasks):
    """Per start, stacked over the tasks: distance x squared turn (m rad^2), itself centred
    per task, and the task-centred miss along x (m)."""
    lever, along = [], []
    for distance, turn, misses in _turns(per_task, tasks):
        squared = distance * turn ** 2
        lever.append(squared - squared.mean())  # centring each task stands in for its intercept
        along.append(misses[:, 0])
    return np.concatenate(lever), np.concatenate(along)


def yaw_shortfall(fit, test, tasks) -> tuple[float, float]:
    """Least-squares slope (on ``fit``) of the along-x miss on distance x squared initial yaw,
    negative where turned starts jump short whichever way they turn, and the share of
    ``test``'s along-x variance that slope explains (R^2 on unseen starts)."""
    lever, along = _turn_lever(fit, tasks)
    slope = float(lever @ along / (lever @ lever))
    lever_t, along_t = _turn_lever(test, tasks)
    r2 = 1 - float(((along_t - slope * lever_t) ** 2).sum() / (along_t ** 2).sum())
    return slope, r2


def yaws_by_seed(per_task, tasks, first_seed: int) -> list[tuple[int, float, float, float]]:
    """Per start (seed): its initial yaw in degrees, averaged over the tasks (a start's noise
    and settle hardly depend on the task), and its sideways and along-x misses in cm,
    task-centred and averaged; the yaws farthest from their mean first."""
    yaw = np.array([np.degrees(_yaw(states)) for states, _ in per_task]).mean(0)

    def centred_cm(column: int) -> np.ndarray:
        return np.array([100 * (m[:, column] - m[:, column].mean()) for _, m in per_task]).mean(0)

    side, along = centred_cm(1), centred_cm(0)
    order = np.argsort(-np.abs(yaw - yaw.mean()))
    return [(first_seed + int(i), float(yaw[i]), float(side[i]), float(along[i])) for i in order]


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("policy", type=Path)
    top.add_argument("--aim-file", type=Path, default=None)
    top.add_argument("--types", nargs="+", default=["over", "down", "up"])
    top.add_argument("--distances", nargs="+", type=float, default=[0.4, 0.5, 0.6, 0.7])
    top.add_argument("--fit-seeds", nargs=2, type=int, default=[1000, 40], metavar=("FIRST", "N"))
    top.add_argument("--test-seeds", nargs=2, type=int, default=[2000, 20], metavar=("FIRST", "N"))
    top.add_argument("--ridge", nargs="+", type=float, default=[1.0, 10.0, 100.0, 1000.0],
                     help="ridge penalties to try (standardised inputs); each is reported")
    args = top.parse_args()
    configure_cpu_runtime()
    fit_first, fit_n = args.fit_seeds
    test_first, test_n = args.test_seeds
    if fit_first < test_first + test_n and test_first < fit_first + fit_n:
        raise SystemExit("miss_scatter: --fit-seeds and --test-seeds overlap")
    policy = Policy(args.policy)
    aim = Aim.load(args.aim_file) if args.aim_file is not None else None
    if aim is not None and set(aim.cpu_seeds()) & set(range(test_first, test_first + test_n)):
        print("miss_scatter: note: the aim was fitted on some of the test seeds", flush=True)
    tasks = evaluation.grid_tasks(args.types, args.distances)
    fit = episodes(policy, aim, tasks, fit_first, fit_n)
    test = episodes(policy, aim, tasks, test_first, test_n)
    print("| type | distance | along x: sd | across: sd |\n|---|---|---|---|")
    for task, (_, misses) in zip(tasks, test, strict=True):
        sd = 100 * misses.std(0)
        print(f"| {task.kind} | {100 * task.distance:.0f} cm | {sd[0]:.2f} cm | {sd[1]:.2f} cm |")
    print(f"\ninitial state -> miss, ridge fit on {fit_n} seeds per task, R^2 on {test_n} unseen:")
    for lam in args.ridge:
        r2 = ridge_r2(fit, test, [t.distance for t in tasks], lam)
        print(f"  ridge {lam:g}: along x {r2[0]:.2f}, across {r2[1]:.2f}")
    slope, yaw_sd = yaw_slope(test, tasks)
    print(f"sideways miss per (distance x initial yaw): {slope:.2f} "
          "(1: the initial heading error is kept, 0: corrected)")
    short, short_r2 = yaw_shortfall(fit, test, tasks)
    print(f"along-x miss per (distance x initial yaw^2), fitted on the {fit_n}: {short:.2f} per rad^2 "
          f"(negative: a turned start jumps short), R^2 on the {test_n} unseen {short_r2:.2f}")
    print("initial yaw per test start (mean over the tasks), farthest from the mean first, and "
          "its task-centred misses:")
    for seed, yaw, side, along in yaws_by_seed(test, tasks, test_first):
        print(f"  seed {seed}: yaw {yaw:+.2f} deg, sideways miss {side:+.2f} cm, "
              f"along x {along:+.2f} cm")
    far = max(args.distances)
    print(f"initial yaw sd {yaw_sd:.3f} rad: a sideways sd of {100 * slope * far * yaw_sd:.2f} cm "
          f"at {100 * far:.0f} cm comes from it")


if __name__ == "__main__":
    main()
