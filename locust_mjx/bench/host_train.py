"""Training with the envs in CPU MuJoCo (``env.impl='mujoco'``) against MJX on the same CPU.

Per core count of ``--host-cores`` (default: 2, and every core) and per back end of
``--host-impls``: our SAC's training env steps/s and gradient steps/s at the ``--host-preset``'s
size (the cpu preset; ``--sac.*`` overrides apply), and for CPU MuJoCo the batch's collection
rate alone (random actions, no learning). MJX's row is :func:`sac_rates.sac_section`, the
``sac`` section's measurement; CPU MuJoCo's times :class:`locust_mjx.learn.host_loop.HostTrainer`'s
epoch the same way (an untimed first epoch, which compiles, then the best of ``--sac.repeats``).

Each row runs in a child process pinned to its cores (``os.sched_setaffinity`` before JAX starts,
so that XLA's thread pools and the env threads have only those) with JAX on the CPU, so that a
machine with an accelerator still compares the two back ends on its CPU cores.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from locust_mjx.bench import common
from locust_mjx.bench.config import SacBench
from locust_mjx.core.serialize import from_json, to_json

HOST_IMPLS = ("jax", "mujoco")


def core_counts(asked: list[int] | None, all_cores: int) -> list[int]:
    """The core counts to measure at: ``asked``, or 2 and every core (once each, at most all)."""
    counts = asked if asked else [2, all_cores]
    bad = [n for n in counts if n < 1]
    if bad:
        raise ValueError(f"--host-cores {bad}: each must be >= 1")
    return sorted({min(n, all_cores) for n in counts})


def host_rates(train, threads: int, repeats: int, collect_seconds: float) -> dict:
    """CPU MuJoCo: the training epoch's rates, and the collection rate alone."""
    import jax  # noqa: PLC0415  (the child imports JAX after pinning its cores)
    import numpy as np  # noqa: PLC0415

    from locust_mjx.env.host_env import HostBatchEnv  # noqa: PLC0415
    from locust_mjx.learn.agents.sac import SAC  # noqa: PLC0415
    from locust_mjx.learn.host_loop import HostTrainer  # noqa: PLC0415
    from locust_mjx.learn.networks import NetworkConfig  # noqa: PLC0415

    loop = train.loop
    env = HostBatchEnv(train.env, loop.num_envs, threads)
    net = NetworkConfig(env.observation_size, env.action_size, train.actor_hidden,
                        train.critic_hidden)
    trainer = HostTrainer(env, SAC(net, train.sac), loop)
    carry = trainer.prefill(trainer.init(jax.random.PRNGKey(0)))
    t0 = time.perf_counter()
    carry = jax.block_until_ready(trainer.epoch(carry))[0]  # compiles
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        carry = jax.block_until_ready(trainer.epoch(carry))[0]
        best = min(best, time.perf_counter() - t0)
    state, rng, steps = carry.env_state, np.random.default_rng(0), 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < collect_seconds:
        state = env.step(state, rng.uniform(-1.0, 1.0, (loop.num_envs, env.action_size)))
        steps += 1
    collect = loop.num_envs * steps / (time.perf_counter() - t0)
    env.close()
    return {"epoch_s": best, "env_steps_per_s": loop.num_envs * loop.steps_per_epoch / best,
            "grad_steps_per_s": loop.steps_per_epoch * loop.updates_per_step / best,
            "first_epoch_s": first, "collect_env_steps_per_s": collect}


def run_child(spec: dict, timeout_s: float) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}  # MJX on the CPU, beside CPU MuJoCo
    return common.run_child("locust_mjx.bench.host_train", spec, env, timeout_s)


def host_train_section(sac: SacBench, impls: list[str], cores: list[int], collect_seconds: float,
                       compile_cache: bool, timeout_s: float = 1800.0) -> list[dict]:
    bad = [i for i in impls if i not in HOST_IMPLS]
    if bad or not impls:
        raise ValueError(f"--host-impls {bad or 'none'}: choose from {', '.join(HOST_IMPLS)}")
    rows = []
    for n in cores:
        for impl in impls:
            spec = {"sac": to_json(sac), "impl": impl, "cores": n, "collect_seconds": collect_seconds,
                    "compile_cache": compile_cache}
            row = {"impl": impl, "cores": n, **run_child(spec, timeout_s)}
            rows.append(row)
            print_row(row)
    for row in rows:  # CPU MuJoCo over MJX at the same cores
        mjx = next((r for r in rows if r["impl"] == "jax" and r["cores"] == row["cores"]
                    and "failed" not in r), None)
        if row["impl"] == "mujoco" and mjx and "failed" not in row:
            row["train_speed_vs_mjx"] = row["env_steps_per_s"] / mjx["env_steps_per_s"]
    return rows


def print_row(r: dict) -> None:
    head = f"  host_train {r['impl']:<6} {r['cores']:>3} cores "
    if "failed" in r:
        print(head + f"failed: {r['failed']}", flush=True)
        return
    collect = r.get("collect_env_steps_per_s")
    print(head + f"training {r['env_steps_per_s']:>9,.0f} env steps/s, {r['grad_steps_per_s']:>7,.1f} "
          f"grad steps/s" + (f", collection alone {collect:>9,.0f} env steps/s" if collect else ""),
          flush=True)


def _child(spec_path: str, out_path: str) -> None:
    spec = json.loads(Path(spec_path).read_text())
    cores = sorted(os.sched_getaffinity(0))[:spec["cores"]]
    os.sched_setaffinity(0, cores)  # before JAX starts its thread pools
    from locust_mjx.core.runtime import configure_cpu_runtime  # noqa: PLC0415

    configure_cpu_runtime()
    import jax  # noqa: PLC0415

    from locust_mjx.bench.sac_rates import resolve, sac_section  # noqa: PLC0415

    if not spec["compile_cache"]:
        jax.config.update("jax_enable_compilation_cache", False)
    sac = from_json(SacBench, spec["sac"])
    train = resolve(sac)
    train = dataclasses.replace(train, env=dataclasses.replace(train.env, impl=spec["impl"]))
    if spec["impl"] == "jax":
        row = sac_section(train, sac.repeats)
        row = {k: row[k] for k in ("env_steps_per_s", "grad_steps_per_s", "epoch_s",
                                   "epoch_compile_s")}
    else:
        row = host_rates(train, len(cores), sac.repeats, spec["collect_seconds"])
    row.update(envs=train.loop.num_envs, updates_per_step=train.loop.updates_per_step,
               batch_size=train.sac.batch_size, hidden=list(train.critic_hidden),
               cores_seen=len(os.sched_getaffinity(0)), device=str(jax.devices()[0].platform))
    Path(out_path).write_text(json.dumps(row))


if __name__ == "__main__":
    _child(*sys.argv[1:])
