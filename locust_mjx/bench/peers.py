"""(d) the peers: brax's SAC on our MJX env with the same envs, batch, replay ratio and widths,
and Stable-Baselines3's SAC on the CPU twin's gymnasium env (one env).

brax's trainer times each of its epochs itself (``training/sps`` in the metrics it hands to
``progress_fn``, the epoch's env steps over its wall time, evaluation excluded). Its first epoch
includes the compile; the best of the later ones is reported, as for ours. brax SAC has twin Q
networks and no V network, so an update does less work than ours.
"""

from __future__ import annotations

import functools
import time

from locust_mjx.bench.config import Sb3Bench
from locust_mjx.env.config import EnvConfig
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.wrappers import wrap_for_training
from locust_mjx.run.config import TrainConfig


def brax_sac_section(train: TrainConfig, repeats: int, eval_envs: int) -> dict:
    from brax.training.agents.sac import networks as sac_networks  # noqa: PLC0415  (slow import)
    from brax.training.agents.sac import train as brax_sac  # noqa: PLC0415

    loop, sac = train.loop, train.sac
    per_epoch, prefill = loop.num_envs * loop.steps_per_epoch, loop.num_envs * loop.prefill_steps
    epochs = 1 + repeats
    sps: list[float] = []
    t0 = time.perf_counter()
    # num_evals = epochs + 1: brax evaluates once before training, then after each epoch, and
    # sizes each epoch as (num_timesteps - prefill) / (num_evals - 1) / num_envs = steps_per_epoch
    brax_sac.train(
        environment=LocustEnv(train.env), num_timesteps=prefill + epochs * per_epoch,
        episode_length=train.env.episode_steps(), wrap_env_fn=wrap_for_training,
        num_envs=loop.num_envs, num_eval_envs=eval_envs, learning_rate=sac.critic_lr,
        discounting=sac.discount, batch_size=sac.batch_size, num_evals=epochs + 1,
        normalize_observations=sac.normalize_obs, reward_scaling=sac.reward_scale, tau=sac.tau,
        min_replay_size=prefill, max_replay_size=loop.replay_capacity,
        grad_updates_per_step=loop.updates_per_step, seed=0,
        network_factory=functools.partial(sac_networks.make_sac_networks,
                                          hidden_layer_sizes=tuple(train.critic_hidden)),
        progress_fn=lambda _, m: sps.append(float(m["training/sps"])) if "training/sps" in m else None)
    wall = time.perf_counter() - t0
    if len(sps) != epochs:
        raise RuntimeError(f"brax SAC reported {len(sps)} epochs, expected {epochs}")
    best = max(sps[1:])
    return {"num_envs": loop.num_envs, "steps_per_epoch": loop.steps_per_epoch,
            "updates_per_step": loop.updates_per_step, "batch_size": sac.batch_size,
            "env_steps_per_s": best, "grad_steps_per_s": best / loop.num_envs * loop.updates_per_step,
            "first_epoch_s": per_epoch / sps[0], "epoch_sps": sps, "wall_s": wall}


def sb3_sac_section(cfg: Sb3Bench) -> dict:
    try:
        import torch  # noqa: PLC0415  (optional: not a dependency of locust_mjx)
        from stable_baselines3 import SAC  # noqa: PLC0415
    except ImportError as err:
        return {"skipped": f"stable_baselines3 does not import ({err})"}
    from locust_mjx.env.cpu_env import LocustGymEnv  # noqa: PLC0415

    model = SAC("MlpPolicy", LocustGymEnv(EnvConfig()), learning_starts=cfg.learning_starts,
                batch_size=cfg.batch_size, buffer_size=cfg.learning_starts + cfg.warmup_steps + cfg.steps,
                train_freq=1, gradient_steps=1, policy_kwargs={"net_arch": list(cfg.hidden)},
                device=cfg.device, seed=0, verbose=0)
    model.learn(cfg.learning_starts + cfg.warmup_steps)
    t0 = time.perf_counter()
    model.learn(cfg.steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    return {"num_envs": 1, "batch_size": cfg.batch_size, "hidden": list(cfg.hidden),
            "device": str(model.device), "torch": torch.__version__,
            "env_steps_per_s": cfg.steps / dt, "grad_steps_per_s": cfg.steps / dt}
