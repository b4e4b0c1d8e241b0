"""Aim correction: the target a policy is shown, moved along x so that its jumps land on the
real one.

A goal-conditioned policy that lands 3 cm short at 60 cm lands on target when shown a target a
little further. :func:`fit` measures that shift per task type and distance by fixed-point
rounds: run noisy episodes with the current shifts, then move each shift by minus the mean
signed miss along x. By default it fits in MJX, the simulator the policy trained in, so that
eval.py ``--aim``, which applies the shifts in CPU MuJoCo, tests them in a simulator they were
not fitted in. ``--simulator cpu`` fits in the CPU twin itself, on episode seeds from 1000 on,
apart from the ones eval.py measures with; that also removes the part of the bias that comes
from the gap between the simulators. Between fitted distances a
shift is interpolated linearly; beyond the ends it is held constant.

    python -m locust_mjx.aim POLICY_DIR --types over down up --distances 0.4 0.5 0.6 0.7 \\
        --seeds 16 --rounds 3                                   # writes POLICY_DIR/aim.json

The shifts are fitted with the default obstacle (:class:`FixedTask`), the target straight ahead,
and applied at any height and sideways offset (they move the target along x only).
The correction removes a bias; it does not remove the spread of the landings from one noisy
start to the next. That spread is the policy's own, for training to reduce.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from locust_mjx import features as F
from locust_mjx.tasks import FixedTask

FORMAT = "locust-mjx-aim/1"
AIM_NAME = "aim.json"
# the x component of the observation's "target - torso" slot, and that slot's scale
TARGET_X = F.slot_start("target")
TARGET_SCALE = next(scale for name, _, scale in F.OBS_SLOTS if name == "target")


class AimError(ValueError):
    """An aim file that cannot be used; the message names the file and the problem."""


def shift_target(obs, dx):
    """Observations (one or a batch, numpy or jax) with the target moved ``dx`` m along x."""
    if isinstance(obs, np.ndarray):
        out = obs.copy()
        out[..., TARGET_X] += dx * TARGET_SCALE
        return out
    return obs.at[..., TARGET_X].add(dx * TARGET_SCALE)


@dataclass(frozen=True)
class Aim:
    """Shifts along x (m) per task type, at increasing distances (m)."""

    distances: dict[str, tuple[float, ...]]
    offsets: dict[str, tuple[float, ...]]
    fitted: dict = field(default_factory=dict)
    """how the shifts were measured: simulator, seeds, rounds, every round's misses, the
    obstacle they were fitted with"""

    def __post_init__(self):
        if set(self.distances) != set(self.offsets) or not self.distances:
            raise AimError("aim: distances and offsets must name the same, non-empty, task types")
        for kind, d in self.distances.items():
            o = self.offsets[kind]
            if len(d) != len(o) or not d:
                raise AimError(f"aim: {kind} has {len(d)} distances and {len(o)} offsets")
            if np.any(np.diff(d) <= 0):
                raise AimError(f"aim: {kind} distances {list(d)} do not increase")
            if not all(math.isfinite(x) for x in (*d, *o)):
                raise AimError(f"aim: {kind} has a value that is not finite")

    def offset(self, task: FixedTask) -> float:
        """The shift for a task: interpolated in distance, held constant beyond the fitted ones."""
        if task.kind not in self.distances:
            raise AimError(f"aim: fitted for {sorted(self.distances)}, not for {task.kind!r} "
                           "tasks: fit it for them too (python -m locust_mjx.aim --types ...)")
        return float(np.interp(task.distance, self.distances[task.kind], self.offsets[task.kind]))

    def cpu_seeds(self) -> range:
        """The CPU twin's episode seeds the shifts were fitted on (empty for an MJX fit): an
        evaluation on any of them measures the fit's own episodes."""
        f = self.fitted
        if f.get("simulator") != "cpu" or not all(k in f for k in ("seed", "seeds", "rounds")):
            return range(0)
        return range(int(f["seed"]), int(f["seed"]) + int(f["seeds"]) * int(f["rounds"]))

    def to_json(self) -> dict:
        return {"format": FORMAT, "fitted": self.fitted,
                "types": {k: {"distance_m": list(self.distances[k]),
                              "offset_m": list(self.offsets[k])} for k in self.distances}}

    @classmethod
    def load(cls, path: Path) -> Aim:
        path = Path(path)
        if not path.is_file():
            raise AimError(f"{path} is missing: fit one with python -m locust_mjx.aim")
        try:
            data = json.loads(path.read_text())
            if data.get("format") != FORMAT:
                raise ValueError(f"format {data.get('format')!r}, expected {FORMAT!r}")
            types = data["types"]
            return cls({k: tuple(map(float, v["distance_m"])) for k, v in types.items()},
                       {k: tuple(map(float, v["offset_m"])) for k, v in types.items()},
                       data.get("fitted", {}))
        except KeyError as err:
            raise AimError(f"{path} is not a usable aim file: it has no {err} entry") from err
        except (ValueError, TypeError, AttributeError) as err:  # AimError is a ValueError
            raise AimError(f"{path} is not a usable aim file: {err}") from err


def fixed_point(measure: Callable[[np.ndarray], np.ndarray], start: np.ndarray,
                rounds: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Shifts after ``rounds`` updates ``shift -= measure(shift)``, where ``measure`` gives the
    mean signed miss along x of each task at those shifts; also every round's misses (measured
    before that round's update, so the returned shifts themselves are not measured). A policy
    whose landing moves about as far as its target converges in a few rounds."""
    shift, misses = np.asarray(start, float), []
    for _ in range(rounds):
        miss = np.asarray(measure(shift), float)
        misses.append(miss)
        shift = shift - miss
    return shift, misses


def mjx_episodes(policy, tasks: Sequence[FixedTask], seeds: int):
    """A jitted ``run(shifts, key)``: :func:`~locust_mjx.training.episode_ends` of ``policy``
    (deterministic) in MJX on ``seeds`` noisy starts per task, task-major (the seeds of task 0,
    then of task 1, ...), each episode shown its target moved by its entry of ``shifts`` (m)."""
    import jax
    import jax.numpy as jnp

    from locust_mjx import training
    from locust_mjx.env import LocustEnv
    from locust_mjx.evaluation import env_config_of

    env = LocustEnv(env_config_of(policy))
    batch = jax.tree.map(lambda *x: jnp.stack(x), *[t.to_task() for t in tasks for _ in range(seeds)])
    act = jax.vmap(policy.apply, in_axes=(None, 0))
    run = jax.jit(lambda params, shifts, key: training.episode_ends(
        env, lambda obs: act(params, shift_target(obs, shifts)), batch, key, env.cfg.episode_steps()))
    return lambda shifts, key: run(policy.params, shifts, key)


def mjx_miss(policy, tasks: Sequence[FixedTask], seeds: int, key) -> Callable[[np.ndarray], np.ndarray]:
    """``measure`` for :func:`fixed_point`: the mean signed miss along x of ``seeds`` noisy MJX
    episodes per task (a new draw of starts each call, one compile)."""
    import jax
    import jax.numpy as jnp

    run, calls = mjx_episodes(policy, tasks, seeds), itertools.count()

    def measure(shift: np.ndarray) -> np.ndarray:
        out = run(jnp.repeat(jnp.asarray(shift, jnp.float32), seeds),
                  jax.random.fold_in(key, next(calls)))
        if np.any(np.asarray(out["nonfinite"]) > 0):
            raise AimError("aim: an MJX episode diverged; its miss would be meaningless")
        return np.asarray(out["overshoot"]).reshape(len(tasks), seeds).mean(axis=1)

    return measure


def cpu_miss(policy, tasks: Sequence[FixedTask], seeds: int,
             first_seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """``measure`` for :func:`fixed_point` in the CPU MuJoCo twin: eval.py's episodes, on seeds
    ``first_seed`` onwards, ``seeds`` new ones per call (keep them apart from eval.py's 0, 1, ...,
    which then measure the fit on starts it has not seen)."""
    from locust_mjx import evaluation
    from locust_mjx.cpu_env import CpuLocustEnv

    twin, calls = CpuLocustEnv(evaluation.env_config_of(policy)), itertools.count()

    def miss(task, dx, seed):
        m = evaluation.run_episode(twin, policy, task, seed, dx).metrics
        if not np.isfinite(m.landing_x):
            raise AimError(f"aim: the CPU episode of {task} with seed {seed} diverged")
        return m.landing_x - m.target_x

    def measure(shift: np.ndarray) -> np.ndarray:
        start = first_seed + next(calls) * seeds
        return np.array([np.mean([miss(t, dx, start + k) for k in range(seeds)])
                         for t, dx in zip(tasks, shift, strict=True)])

    return measure


SIMULATORS = ("mjx", "cpu")


def fit(policy, kinds: Sequence[str], distances: Sequence[float], seeds: int, rounds: int,
        seed: int = 0, simulator: str = "mjx") -> Aim:
    """Fit the shifts of ``policy`` on every (kind, distance), default obstacle, in MJX (``seed``
    keys its noise) or in the CPU twin (``seed`` is the first episode seed)."""
    if seeds < 2 or rounds < 1:
        raise ValueError(f"aim: seeds = {seeds} must be >= 2 and rounds = {rounds} >= 1")
    if simulator not in SIMULATORS:
        raise ValueError(f"aim: simulator {simulator!r}; choose from {SIMULATORS}")
    ds = sorted(set(distances))
    tasks = [FixedTask(k, d) for k in kinds for d in ds]
    if simulator == "mjx":
        import jax

        measure = mjx_miss(policy, tasks, seeds, jax.random.PRNGKey(seed))
    else:
        measure = cpu_miss(policy, tasks, seeds, seed)
    shift, misses = fixed_point(measure, np.zeros(len(tasks)), rounds)
    table = shift.reshape(len(kinds), len(ds))
    default = FixedTask()
    fitted = {"simulator": simulator, "seed": seed, "seeds": seeds, "rounds": rounds,
              "miss_m_per_round": [m.tolist() for m in misses],
              "tasks": [[t.kind, t.distance] for t in tasks],
              "obstacle": {"height_m": default.height, "depth_m": default.depth,
                           "obstacle_x_m": default.obstacle_x}}
    return Aim({k: tuple(ds) for k in kinds},
               {k: tuple(float(x) for x in table[i]) for i, k in enumerate(kinds)}, fitted)


def main(argv: list[str] | None = None) -> int:
    import argparse

    from locust_mjx.runtime import configure_cpu_runtime

    top = argparse.ArgumentParser(description=__doc__,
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
    args = top.parse_args(argv)
    configure_cpu_runtime()
    from locust_mjx.policy import Policy, PolicyError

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
                  args.simulator)
    except (PolicyError, ValueError) as err:
        print(err if str(err).startswith("aim:") else f"aim: {err}", file=sys.stderr)
        return 2
    misses = np.array(aim.fitted["miss_m_per_round"]) * 100
    print("| task | shift | " + " | ".join(f"miss, round {i + 1}" for i in range(len(misses)))
          + " |\n|---|---|" + "---|" * len(misses))
    for i, (kind, d) in enumerate(aim.fitted["tasks"]):
        row = " | ".join(f"{m:+.2f} cm" for m in misses[:, i])
        print(f"| {kind} {100 * d:.0f} cm | {100 * aim.offset(FixedTask(kind, d)):+.2f} cm | {row} |")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(aim.to_json(), indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
