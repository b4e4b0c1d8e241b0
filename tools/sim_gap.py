"""A policy's landings in MJX, the simulator it trained in, beside eval.py's in CPU MuJoCo.

    python tools/sim_gap.py results/gpu_all/policy results/gpu_all/eval/eval.json --seeds 10

For every task of the eval JSON it runs the same number of noisy episodes in the MJX env
(deterministic policy, the env's own initial-state noise, which draws other states than the CPU
twin's seeds). It then prints, per task, the mean signed overshoot along x (with its standard
error) and the mean landing error in each simulator, their difference, that difference over
its standard error, and each simulator's landings over 3 cm (or flipped or diverged: the
accuracy target's per-landing bound, as eval.py counts it), with a last line for the whole grid
and its Wilson intervals. If the two agree, a miss that eval.py measures is the policy's own,
and more training in MJX can remove it. If they differ, the gap between the
simulators is part of the miss. The landing point is the torso at the episode's first end
(settled, flipped or the time limit), as in eval.py. An MJX episode whose physics diverged has
no landing: it is left out of that task's MJX columns and counted in the last one.
"""

import argparse
import json
from pathlib import Path

from locust_mjx.core.runtime import configure_cpu_runtime

configure_cpu_runtime()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from locust_mjx.env.tasks import FixedTask  # noqa: E402
from locust_mjx.evaluate import mjx as mjx_eval  # noqa: E402
from locust_mjx.evaluate.aim_fit import mjx_episodes  # noqa: E402
from locust_mjx.evaluate.evaluation import episode_missed, wilson_interval  # noqa: E402
from locust_mjx.learn.policy import Policy  # noqa: E402


def mjx_landings(policy: Policy, tasks: list[FixedTask], seeds: int, key) -> np.ndarray:
    """(len(tasks) * seeds, 4): landing x minus target x and the horizontal miss, in m, whether
    the episode diverged (1.0; its first two columns are then NaN), and whether it breaks the
    per-landing bound (1.0: over 3 cm, flipped or diverged, as evaluation.landings_over)."""
    out = mjx_episodes(policy, tasks, seeds)(jnp.zeros(len(tasks) * seeds), key)
    bad = np.asarray(out["nonfinite"]) > 0
    landed = [np.where(bad, np.nan, np.asarray(out[k])) for k in ("overshoot", "distance")]
    missed = mjx_eval.landings_over_mask(out).astype(np.float64)
    return np.stack([*landed, bad.astype(np.float64), missed], axis=1)


def rate(k: int, n: int) -> str:
    low, high = wilson_interval(k, n)
    return f"{k} / {n} ({100 * k / n:.1f}%, {100 * low:.1f}-{100 * high:.1f}%)"


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("policy", type=Path)
    top.add_argument("eval_json", type=Path, help="eval.py --json of the same policy")
    top.add_argument("--seeds", type=int, default=10, help="MJX episodes per task")
    args = top.parse_args()
    report = json.loads(args.eval_json.read_text())
    by_task: dict[FixedTask, list[dict]] = {}
    for ep in report["episodes"]:
        by_task.setdefault(FixedTask(**ep["task"]), []).append(ep)
    tasks = list(by_task)
    out = mjx_landings(Policy(args.policy), tasks, args.seeds, jax.random.PRNGKey(0))
    print("| task | MJX overshoot | CPU overshoot | CPU - MJX | gap / its s.e. | MJX error "
          "| CPU error | MJX over 3 cm | CPU over 3 cm | MJX diverged |\n"
          "|---|---|---|---|---|---|---|---|---|---|")
    for i, task in enumerate(tasks):
        rows = out[i * args.seeds:(i + 1) * args.seeds]
        mjx = 100 * rows[rows[:, 2] == 0, :2]
        cpu = np.array([100 * (e["landing_x"] - e["target_x"]) for e in by_task[task]])
        cpu_err = np.mean([e["error_cm"] for e in by_task[task]])
        se_mjx, se_cpu = (np.std(x, ddof=1) / np.sqrt(x.size) for x in (mjx[:, 0], cpu))
        gap = cpu.mean() - mjx[:, 0].mean()
        print(f"| {task.kind} {100 * task.distance:.0f} cm | {mjx[:, 0].mean():+.2f} +- {se_mjx:.2f} cm "
              f"| {cpu.mean():+.2f} +- {se_cpu:.2f} cm | {gap:+.2f} cm "
              f"| {abs(gap) / np.hypot(se_mjx, se_cpu):.1f} "
              f"| {mjx[:, 1].mean():.2f} cm | {cpu_err:.2f} cm | {int(rows[:, 3].sum())} "
              f"| {sum(map(episode_missed, by_task[task]))} | {int(rows[:, 2].sum())} |")
    cpu_all = [e for eps in by_task.values() for e in eps]
    print(f"\nlandings over 3 cm: MJX {rate(int(out[:, 3].sum()), len(out))}; "
          f"CPU MuJoCo {rate(sum(map(episode_missed, cpu_all)), len(cpu_all))}")


if __name__ == "__main__":
    main()
