"""Data-parallel checks on 4 virtual CPU devices, run as their own process by
tests/test_scaling.py (the device count must be fixed before JAX starts, and the rest of the
suite runs on one device). Prints one JSON object of measured numbers; the test asserts on them.

    XLA_FLAGS=--xla_force_host_platform_device_count=4 python tests/multidevice_checks.py OUT_DIR
"""

import json
import sys
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from locust_mjx.core.runtime import configure_cpu_runtime
from locust_mjx.env.probes import PointMass
from locust_mjx.learn import parallel
from locust_mjx.learn.agents.sac import SAC, SACConfig
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.normalizer import Normalizer
from locust_mjx.learn.replay import Transition
from locust_mjx.learn.training import LoopConfig, Trainer
from locust_mjx.run.checkpoint import Checkpointer


def max_diff(a, b) -> float:
    return max(float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def global_batch(n: int, obs: int, act: int) -> Transition:
    rng = np.random.default_rng(0)
    f = partial(jnp.asarray, dtype=jnp.float32)
    return Transition(obs=f(rng.normal(size=(n, obs))), action=f(rng.uniform(-1, 1, (n, act))),
                      reward=f(rng.normal(size=n)), next_obs=f(rng.normal(size=(n, obs))),
                      terminated=f(rng.uniform(size=n) < 0.2), truncated=f(rng.uniform(size=n) < 0.1))


def sharded_update_vs_single(mesh) -> dict:
    """Three SAC updates on one global batch of 32: 4 devices x 8 rows vs one device x 32."""
    net, cfg = NetworkConfig(3, 2, (16,), (16,)), SACConfig(batch_size=32)
    single, sharded = SAC(net, cfg), SAC(net, cfg, axis_name=parallel.AXIS)
    batch = global_batch(32, 3, 2)
    state = single.init(jax.random.PRNGKey(0))
    state = state.replace(normalizer=state.normalizer.update(batch.obs))
    step = jax.jit(jax.shard_map(sharded.update, mesh=mesh, in_specs=(P(), P(parallel.AXIS), P()),
                                 out_specs=(P(), P()), check_vma=False))
    a, b = state, state
    for i in range(3):
        key = jax.random.PRNGKey(10 + i)
        a, _ = single.update(a, batch, key)
        b, metrics = step(b, batch, key)
    moved = max_diff(a.params, state.params)
    norm = jax.jit(jax.shard_map(lambda n, x: n.update(x, parallel.AXIS), mesh=mesh,
                                 in_specs=(P(), P(parallel.AXIS)), out_specs=P(), check_vma=False))
    n0 = Normalizer.create(3).update(batch.obs[:8])
    return {"update_max_diff": max_diff(a.params, b.params), "update_moved": moved,
            "normalizer_max_diff": max_diff(n0.update(batch.obs), norm(n0, batch.obs))}


def point_mass_trainer(devices) -> tuple[SAC, Trainer]:
    sac = SAC(NetworkConfig(2, 1, (32, 32), (32, 32)),
              SACConfig(batch_size=64, discount=0.9, actor_lr=1e-3, critic_lr=1e-3))
    loop = LoopConfig(num_envs=16, steps_per_epoch=20, updates_per_step=2, prefill_steps=20,
                      replay_capacity=20000)
    return sac, Trainer(PointMass(), 20, sac, loop, devices=devices)


def point_mass_returns(sac: SAC, state) -> dict:
    env = PointMass()
    state = jax.device_put(state, jax.devices()[0])
    learned, best, final = [], [], []
    for x0 in np.linspace(-1.0, 1.0, 9):
        s = env.reset(jax.random.PRNGKey(0)).replace(data=jnp.float32(x0), obs=env._obs(x0))
        total = 0.0
        for _ in range(20):
            s = env.step(s, sac.act(state, s.obs[None], None, deterministic=True)[0])
            total += float(s.reward)
        learned.append(total)
        best.append(env.optimal_return(float(x0)))
        final.append(float(s.metrics["distance"]))
    return {"learned": learned, "optimal": best, "final_distance": final}


def sharded_learning_and_resume(out: Path) -> dict:
    devices = jax.devices()
    sac, trainer4 = point_mass_trainer(devices)
    carry = trainer4.prefill(trainer4.init(jax.random.PRNGKey(0)))
    filled = int(carry.buffer.size)
    saved = jax.device_get(trainer4.to_saved(carry).buffer.data.obs)
    rows_used = np.flatnonzero(np.any(saved != 0, axis=1))
    results = {"prefill_size": filled, "canonical_rows_used": [int(rows_used.min()), int(rows_used.max())],
               "replay_shards": [len(s.data) for s in carry.buffer.data.obs.addressable_shards]}
    for _ in range(25):
        carry, metrics = trainer4.epoch(carry)
    results.update(point_mass_returns(sac, carry.agent))
    results["epoch_metrics_finite"] = bool(all(np.isfinite(float(v)) for k, v in metrics.items()
                                               if not k.startswith("episode/")))
    # checkpoint on 4 devices, resume on 2 and on 1
    ckpt = Checkpointer(out / "ckpt")
    ckpt.save(25, trainer4.to_saved(carry))
    ckpt.close()
    canonical4 = jax.device_get(trainer4.to_saved(carry))
    for n in (2, 1):
        _, trainer = point_mass_trainer(devices[:n] if n > 1 else None)
        like = trainer.init(jax.random.PRNGKey(1))
        restored = trainer.from_saved(Checkpointer(out / "ckpt").restore(like))
        back = jax.device_get(trainer.to_saved(restored))
        results[f"resume_on_{n}_max_diff"] = max_diff(canonical4.buffer, back.buffer) + max_diff(
            canonical4.agent.params, back.agent.params)
        nxt, metrics = trainer.epoch(restored)
        results[f"resume_on_{n}_env_steps"] = int(nxt.env_steps)
        results[f"resume_on_{n}_loss_q"] = float(metrics["loss/q"])
    return results


def main(out: Path) -> None:
    configure_cpu_runtime()
    assert jax.device_count() == 4, jax.devices()
    mesh = parallel.make_mesh(jax.devices())
    results = {"devices": jax.device_count(), **sharded_update_vs_single(mesh),
               **sharded_learning_and_resume(out)}
    print(json.dumps(results))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
