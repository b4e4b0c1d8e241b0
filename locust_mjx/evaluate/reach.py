"""Whether a row is reachable at all under a given physics: an open-loop action sequence
searched by the cross-entropy method in CPU MuJoCo, with no policy and no learning.

    python -m locust_mjx.evaluate.reach [--friction 0.5] [--kind flat] [--distance 0.7]
        [--objective reach|target] [--policy POLICY] [--out FILE.json]
        (python -m locust_mjx.evaluate.reach --help)

The sequence is a base plus a piecewise-linear residual on a few knots (control steps after the
start's hold), one value per actuator and knot. The base is the scripted jump's femur push
(:mod:`locust_mjx.robot.scripted`), or a policy's own actions at nominal physics from the same
start (``--base policy --policy POLICY``). Each candidate is one episode of the CPU twin, measured as
eval.py measures one (:func:`locust_mjx.evaluate.evaluation.measure`): ``reach`` scores the rest
point's distance from the start along x, ``target`` minus the landing error from the task's
target. An episode that flips, hits with its torso or diverges scores below every one that does
not.

A sequence found is a proof that the row can be done from that start under that physics: a
policy could play it. A search that finds none proves nothing by itself, which is why the same
search is run at nominal physics beside it (docs/robustness.md).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Literal

import numpy as np

from locust_mjx import constants as C
from locust_mjx.core.cli_help import run_command
from locust_mjx.core.serialize import to_json
from locust_mjx.env.config import EnvConfig, InitNoise, PhysicsRanges
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate.evaluation import env_config_of, measure, record_episode
from locust_mjx.learn.policy import Policy, PolicyError

BAD = -1000.0
"""added to the score of an episode that flips, hits with its torso or diverges: far below any
other episode's, in m (reach) as in cm (target)"""


@dataclasses.dataclass
class ReachConfig:
    friction: float = 0.5
    """sliding friction of every contact (the model's 0.9; the training range's low end 0.5)"""
    mass_scale: float = 1.0
    """robot mass and inertia scale"""
    motor_scale: float = 1.0
    """motor strength scale"""
    kind: str = "flat"
    """task type: over, down, up or flat"""
    distance: float = 0.7
    """target distance, m"""
    objective: Literal["reach", "target"] = "reach"
    """reach: the farthest rest point without a flip or torso hit; target: the smallest landing
    error from the task's target"""
    policy: Path | None = None
    """a policy whose env config (hold, episode length) the search uses; without it the default
    env's"""
    base: Literal["scripted", "policy"] = "scripted"
    """what the residual is added to: the scripted jump's femur push, or the policy's own actions
    at nominal physics from the same start (needs --policy)"""
    start_from: Path | None = None
    """a previous search's JSON whose best sequence is the base instead (same env: hold and
    episode length)"""
    seed: int = 0
    """the start's seed (its noise as eval.py draws it)"""
    knots: tuple[int, ...] = (0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 24, 28, 34, 40, 50, 65, 90, 130)
    """control steps after the hold at which the residual has a free value per actuator; linear
    between them, the last one's after"""
    iterations: int = 25
    """cross-entropy iterations"""
    population: int = 48
    """candidates per iteration"""
    elites: int = 8
    """best candidates that set the next iteration's mean and spread"""
    init_std: float = 0.3
    """the residual's first spread, action units"""
    min_std: float = 0.02
    """the spread never falls below this, action units"""
    search_seed: int = 0
    """seed of the candidates' draws"""
    workers: int = 2
    """processes that replay candidates side by side"""
    check_frictions: tuple[float, ...] = (0.5, 0.7, 0.9, 1.4)
    """the best sequence is replayed at each of these frictions too (the other factors as set):
    how much an open-loop sequence depends on the floor"""
    verbose: bool = True
    """print each iteration's scores"""
    out: Path | None = None
    """write the search (config, best sequence, its measures, the scores per iteration) here"""


def env_config(cfg: ReachConfig, policy: Policy | None, nominal: bool = False) -> EnvConfig:
    """The twin's config: the policy's (or the default env's) at the study's fixed physics (the
    model's own with ``nominal``) and the reporting starts' noise."""
    physics = PhysicsRanges() if nominal else PhysicsRanges.fixed(
        friction=cfg.friction, mass_scale=cfg.mass_scale, motor_scale=cfg.motor_scale)
    if policy is not None:
        return env_config_of(policy, physics)
    return dataclasses.replace(EnvConfig(), physics=physics, noise=InitNoise())


def scripted_base(steps: int, hold: int, control_dt: float) -> np.ndarray:
    """The scripted jump's femur command per control step (push, then tuck; forelimbs idle),
    starting when the hold ends."""
    from locust_mjx.robot.scripted import JUMP_PUSH_S, JUMP_TUCK

    base = np.zeros((steps, C.NUM_ACTUATORS))
    t = (np.arange(steps) - hold) * control_dt
    base[:, C.HIND_ACTUATOR_ID] = np.where(t < 0, 0.0, np.where(t < JUMP_PUSH_S, 1.0, JUMP_TUCK))
    return base


def policy_base(twin: CpuLocustEnv, policy: Policy, task: FixedTask, seed: int) -> np.ndarray:
    """The policy's actions per control step on this start, replayed in ``twin``."""
    actions = []

    def act(obs):
        actions.append(np.asarray(policy(obs), dtype=np.float64))
        return actions[-1]

    record_episode(twin, act, task, seed, policy.net.obs_size)
    steps = twin.cfg.episode_steps()
    return np.concatenate([np.array(actions), np.zeros((steps - len(actions), C.NUM_ACTUATORS))])


def residual(params: np.ndarray, knots: tuple[int, ...], steps: int, hold: int) -> np.ndarray:
    """(steps, actuators) residual: ``params`` (knots, actuators) linear between knots placed
    ``hold`` steps in, 0 during the hold, the last knot's value after it."""
    t = np.arange(steps) - hold
    out = np.stack([np.interp(t, knots, params[:, j]) for j in range(params.shape[1])], axis=1)
    return np.where((t >= 0)[:, None], out, 0.0)


def faults(m: dict) -> list[str]:
    """What disqualifies an episode's measures ``m``: a flip, a torso hit, a divergence."""
    return [k for k in ("flipped", "torso_hit", "diverged") if m[k]]


def score(m: dict, objective: str) -> float:
    value = m["travelled_x"] if objective == "reach" else -m["error_cm"]
    return value + (BAD if faults(m) else 0.0)


_WORKER: dict = {}


def _start_worker(cfg: ReachConfig, env_cfg: EnvConfig, base: np.ndarray) -> None:
    _WORKER.update(cfg=cfg, twin=CpuLocustEnv(env_cfg), base=base,
                   task=FixedTask(kind=cfg.kind, distance=cfg.distance))


def play(actions: np.ndarray, twin: CpuLocustEnv, task: FixedTask, seed: int) -> dict:
    """One episode of a fixed action sequence, measured as eval.py measures one, with the rest
    point's distance from the start along x (``travelled_x``, m)."""
    step = iter(range(len(actions)))
    traj, info = record_episode(twin, lambda obs: actions[next(step)], task, seed)
    m = measure(traj, info, task).to_dict()
    m["travelled_x"] = float(traj["pos"][-1, 0] - info["start_pos"][0])
    m["touchdown_travelled_x"] = float(m["touchdown_x"] - info["start_pos"][0])
    return m


def _candidate(params: np.ndarray) -> tuple[float, dict]:
    w = _WORKER
    cfg, twin = w["cfg"], w["twin"]
    hold = twin.cfg.hold_steps
    actions = np.clip(w["base"] + residual(params, cfg.knots, len(w["base"]), hold), -1.0, 1.0)
    m = play(actions, twin, w["task"], cfg.seed)
    return score(m, cfg.objective), m


def search(cfg: ReachConfig, policy: Policy | None = None) -> dict:
    """The cross-entropy search (``policy``: the one ``cfg.policy`` names, loaded); returns what
    ``--out`` writes."""
    if policy is None and cfg.policy is not None:
        policy = Policy(cfg.policy)
    env_cfg = env_config(cfg, policy)
    task = FixedTask(kind=cfg.kind, distance=cfg.distance)
    steps, hold = env_cfg.episode_steps(), env_cfg.hold_steps
    if cfg.start_from is not None:
        base = np.array(json.loads(cfg.start_from.read_text())["best"]["actions"])
    elif cfg.base == "policy":
        base = policy_base(CpuLocustEnv(env_config(cfg, policy, nominal=True)), policy, task, cfg.seed)
    else:
        base = scripted_base(steps, hold, env_cfg.control_dt)
    rng = np.random.default_rng(cfg.search_seed)
    shape = (len(cfg.knots), C.NUM_ACTUATORS)
    mean, std = np.zeros(shape), np.full(shape, cfg.init_std)
    best: tuple[float, np.ndarray, dict] | None = None
    history = []
    context = get_context("spawn")  # JAX is not fork-safe
    with ProcessPoolExecutor(cfg.workers, mp_context=context, initializer=_start_worker,
                             initargs=(cfg, env_cfg, base)) as pool:
        base_score, base_metrics = pool.submit(_candidate, np.zeros(shape)).result()
        for _ in range(cfg.iterations):
            draws = mean + std * rng.standard_normal((cfg.population, *shape))
            draws[0] = mean  # the current mean is always measured too
            results = list(pool.map(_candidate, draws))
            scores = np.array([s for s, _ in results])
            order = np.argsort(-scores)
            elite = draws[order[:cfg.elites]]
            mean, std = elite.mean(axis=0), np.maximum(elite.std(axis=0), cfg.min_std)
            if best is None or scores[order[0]] > best[0]:
                best = (float(scores[order[0]]), draws[order[0]], results[order[0]][1])
            history.append({"best": float(scores[order[0]]), "elite_mean": float(
                scores[order[:cfg.elites]].mean()), "best_so_far": best[0]})
            if cfg.verbose:
                print(f"iteration {len(history)}: best {history[-1]['best']:.4f}, elites' mean "
                      f"{history[-1]['elite_mean']:.4f}, best so far {best[0]:.4f}", flush=True)
    actions = np.clip(base + residual(best[1], cfg.knots, steps, hold), -1.0, 1.0)
    across = [{"friction": f, **play(actions, CpuLocustEnv(env_config(
                  dataclasses.replace(cfg, friction=f), policy)), task, cfg.seed)}
              for f in cfg.check_frictions]
    return {"format": "locust-mjx reach 1", "config": to_json(cfg),
            "env": {"hold_steps": hold, "episode_steps": steps, "control_dt": env_cfg.control_dt},
            "base": {"score": base_score, "metrics": base_metrics},
            "best": {"score": best[0], "metrics": best[2], "actions": actions.tolist()},
            "history": history, "across_friction": across}


def summary_line(result: dict) -> str:
    c, b, m = result["config"], result["base"]["metrics"], result["best"]["metrics"]
    bad = faults(m)
    return (f"{c['kind']} {100 * c['distance']:.0f} cm at friction {c['friction']:g}, mass x"
            f"{c['mass_scale']:g}, motor x{c['motor_scale']:g}, seed {c['seed']}: "
            f"{c['start_from'] or c['base']} base's rest "
            f"{100 * b['travelled_x']:.1f} cm (error {b['error_cm']:.1f} cm); best "
            f"{100 * m['travelled_x']:.1f} cm (error {m['error_cm']:.2f} cm, touchdown at "
            f"{100 * m['touchdown_travelled_x']:.1f} cm"
            f"{', ' + ', '.join(bad) if bad else ''}) after {len(result['history'])} iterations")


def _verdict(m: dict) -> str:
    bad = [k.replace("_", " ") for k in faults(m)]
    return ", ".join(bad) if bad else "no flip"


def table_markdown(results: dict[str, dict]) -> str:
    """One row per search (``{label: the search's JSON}``): the task and physics, what it started
    from, its best sequence's rest point and landing error, and the same sequence's landing error
    at the other frictions it was replayed at."""
    head = ("| search | task | start seed | friction | base | objective | rest, from the start "
            "| landing error | best episode | same actions at friction ... |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for label, r in results.items():
        c, m = r["config"], r["best"]["metrics"]
        base = Path(c["start_from"]).stem if c.get("start_from") else c.get("base", "scripted")
        others = "; ".join(f"{a['friction']:g}: {a['error_cm']:.1f} cm, {_verdict(a)}"
                           for a in r.get("across_friction", []) if a["friction"] != c["friction"])
        rows.append(f"| {label} | {c['kind']} {100 * c['distance']:.0f} cm | {c['seed']} | "
                    f"{c['friction']:g} | {base} | {c['objective']} | "
                    f"{100 * m['travelled_x']:.1f} cm | {m['error_cm']:.2f} cm | {_verdict(m)} | "
                    f"{others or '-'} |")
    return "\n".join([head, *rows])


def check_start_from(cfg: ReachConfig, policy: Policy | None) -> None:
    """Refuse a --start-from file that is not a search of this env (one line, no traceback)."""
    try:
        env = json.loads(cfg.start_from.read_text())["env"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"--start-from {cfg.start_from} is not a reach search's JSON ({err})") from None
    have = env_config(cfg, policy)
    if (env["hold_steps"], env["episode_steps"]) != (have.hold_steps, have.episode_steps()):
        raise ValueError(f"--start-from {cfg.start_from} was searched with a hold of "
                         f"{env['hold_steps']} and {env['episode_steps']} steps, this env has "
                         f"{have.hold_steps} and {have.episode_steps()}: give the same --policy")


def run(cfg: ReachConfig) -> int:
    try:
        FixedTask(kind=cfg.kind, distance=cfg.distance)
        policy = Policy(cfg.policy) if cfg.policy is not None else None
        if policy is None and cfg.base == "policy":
            raise ValueError("--base policy needs --policy POLICY")
        if not 0 < cfg.elites <= cfg.population:
            raise ValueError(f"--elites must be 1 to --population ({cfg.population}), not {cfg.elites}")
        if cfg.iterations < 1 or cfg.workers < 1:
            raise ValueError("--iterations and --workers must be at least 1")
        if list(cfg.knots) != sorted(set(cfg.knots)) or cfg.knots[0] < 0:
            raise ValueError(f"--knots must be increasing control steps from 0, not {cfg.knots}")
        if cfg.start_from is not None:
            check_start_from(cfg, policy)
        if cfg.out is not None and cfg.out.exists():
            raise ValueError(f"{cfg.out} exists; give another --out or remove it")
    except (PolicyError, ValueError) as err:
        print(f"reach: {err}", file=sys.stderr)
        return 2
    result = search(cfg, policy)
    print(summary_line(result))
    if cfg.out is not None:
        cfg.out.parent.mkdir(parents=True, exist_ok=True)
        cfg.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


def main() -> None:
    sys.exit(run_command(ReachConfig, run))


if __name__ == "__main__":
    main()
