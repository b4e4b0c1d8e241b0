"""Evaluation in MJX: a batch of fixed tasks played to their ends on the accelerator, as the
training runs evaluate between epochs, and the summary those runs log and rank policies by.

CPU MuJoCo (:mod:`locust_mjx.evaluate.evaluation`) is the judge of the reported tables; this is
the cheap estimate that picks which policies a run keeps."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from locust_mjx.evaluate.metrics import TARGET_MAX_ERROR, tasks_at_target
from locust_mjx.learn.agents.common import policy_state


def greedy_episode_ends(env, agent, state, tasks, key, episode_length: int) -> dict:
    """:func:`episode_ends` of the learner's deterministic policy (of its actor's moving average
    where it keeps one: :func:`agents.common.policy_state`)."""
    state = policy_state(state)
    return episode_ends(env, lambda obs: agent.act(state, obs, None, deterministic=True), tasks, key,
                        episode_length)


def episode_ends(env, act, tasks, key, episode_length: int) -> dict:
    """Episodes of a batch of tasks (a batched :class:`Task`) in the MJX env, ``act`` mapping the
    batch of observations to actions.

    Per task: return, and at the episode's end (its first done, or the time limit) the distance
    to the target, the signed overshoot along x (torso x minus target x), the signed miss across
    it (``across``: torso y minus target y), flipped, settled, and nonfinite (the physics
    diverged: the env ends such an episode with zeroed metrics, so its distance says nothing);
    and ``hit``, 1 where the torso or a link hit the obstacle at any step of the episode.
    """
    n = tasks.kind.shape[0]
    s0 = env.batch_reset(jax.random.split(key, n), tasks)

    def ends(s):
        out = {k: s.metrics[k] for k in ("distance", "flipped", "settled", "nonfinite")}
        return {**out, "overshoot": s.data.qpos[:, 0] - s.info["target_pos"][:, 0],
                "across": s.data.qpos[:, 1] - s.info["target_pos"][:, 1]}

    def body(carry, _):
        s, ret, alive, final, hit = carry
        s = env.batch_step(s, act(s.obs))
        ret = ret + alive * s.reward
        hit = jnp.maximum(hit, alive * s.metrics["obstacle_hit"])
        final = jax.tree.map(lambda f, e: jnp.where(alive > 0, e, f), final, ends(s))
        return (s, ret, alive * (1.0 - s.done), final, hit), ()

    zeros = jnp.zeros(n)
    final = jax.tree.map(jnp.zeros_like, ends(s0))
    (_, ret, _, final, hit), _ = jax.lax.scan(body, (s0, zeros, jnp.ones(n), final, zeros), None,
                                              length=episode_length)
    return {"return": ret, "hit": hit, **final}


def landings_over_mask(out: dict) -> np.ndarray:
    """Per episode of :func:`episode_ends`' ``out``: whether it breaks eval.py's per-landing
    bound (evaluation.misses_bound: over 3 cm, flipped or diverged; a NaN distance counts as
    over)."""
    return ((np.asarray(out["nonfinite"]) > 0) | (np.asarray(out["flipped"]) > 0)
            | ~(np.asarray(out["distance"]) < TARGET_MAX_ERROR))


def summarize(out: dict, distances: list[float], seeds: int) -> dict:
    """The ``eval/*`` metrics of the episode ends ``out`` of ``seeds`` starts per task, task-major
    (the seeds of task 0, then of task 1, ...), the tasks' target distances ``distances``.

    A diverged episode is no landing, and a hit misses the target as the reported tables count
    it: each counts against its task like a flip."""
    dist, bad = np.asarray(out["distance"]), np.asarray(out["nonfinite"]) > 0
    shape = (len(distances), seeds)
    hit = np.asarray(out["hit"]) > 0
    failed = np.asarray(out["flipped"]) + bad + hit
    per_task, at_target = tasks_at_target(dist.reshape(shape), failed.reshape(shape), distances)
    return {"eval/return": float(np.mean(out["return"])),
            "eval/landing_error_cm": float(np.mean(dist) * 100),
            "eval/max_landing_error_cm": float(np.max(dist) * 100),
            "eval/worst_task_error_cm": float(np.max(per_task) * 100),
            "eval/tasks_at_target": float(np.sum(at_target)),
            # the rate is the measure that does not hang on a task's few starts
            "eval/landings_over": float(np.mean(landings_over_mask(out))),
            "eval/flips": float(np.sum(out["flipped"])),
            "eval/nonfinite": float(np.sum(bad)),
            "eval/hits": float(np.sum(hit)),
            "eval/settled": float(np.mean(out["settled"]))}
