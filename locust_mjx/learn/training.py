"""The off-policy training loop: one jitted, buffer-donating epoch = ``lax.scan`` over (a vmapped
env step of every env, a replay insert, K gradient steps). Python is re-entered once per epoch.

On several devices the same epoch runs inside ``shard_map`` (see :mod:`locust_mjx.learn.parallel`):
each device steps its share of the envs into its share of the replay, samples its share of the
batch, and the agent averages gradients over devices."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from locust_mjx.env.wrappers import wrap_for_training
from locust_mjx.learn import parallel
from locust_mjx.learn.agents.sac import SAC, SACState
from locust_mjx.learn.replay import NStepWindow, ReplayBuffer, Transition


@dataclass(frozen=True)
class LoopConfig:
    """How experience is gathered and replayed."""

    num_envs: int = 8
    """parallel environments"""
    steps_per_epoch: int = 50
    """vectorised env steps per epoch (each is num_envs transitions)"""
    updates_per_step: int = 1
    """gradient steps after each vectorised env step (replay ratio = this * batch / num_envs)"""
    prefill_steps: int = 100
    """vectorised env steps of uniform random actions before learning (of the policy's own
    actions in a run warm-started from a learner snapshot)"""
    replay_capacity: int = 100_000
    """transitions the ring buffer holds"""
    n_step: int = 1
    """n of the n-step returns of the Q target: each replay row sums the discounted rewards of
    up to n steps of one env and bootstraps from the observation n steps ahead, the window cut
    at an episode's end (a termination stops the bootstrap, a time limit bootstraps from the
    last true observation; no window crosses an auto-reset). The last n steps of every env wait
    in the training carry (:class:`replay.NStepWindow`), so a row is written n - 1 steps after
    its first step. 1: one-step transitions, as before n-step existed"""

    store_held_action: bool = False
    """on a step of the start's hold (``EnvConfig.hold_steps``), where the hold PD drove the
    motors, store the hold's action in the replay instead of the policy's, which had no effect
    (off: the policy's, so that every replay row pairs an observation with what the policy
    chose); needs an env with a start hold. Measured with the ``fast`` recipe it diverges
    (results/gpu_fast_held_h200): Q is then unanchored at the policy's actions in held states"""

    def __post_init__(self):
        for name in ("num_envs", "steps_per_epoch", "updates_per_step", "replay_capacity",
                     "n_step"):
            if getattr(self, name) < 1:
                raise ValueError(f"LoopConfig.{name} = {getattr(self, name)} must be >= 1")
        if self.prefill_steps < 0:
            raise ValueError(f"LoopConfig.prefill_steps = {self.prefill_steps} must be >= 0")
        if self.prefill_steps < self.n_step - 1:  # else the first updates sample an empty replay
            raise ValueError(f"LoopConfig.prefill_steps = {self.prefill_steps} must be >= n_step "
                             f"- 1 = {self.n_step - 1}: the first n - 1 steps write no n-step row")
        if self.num_envs > self.replay_capacity:
            raise ValueError(f"LoopConfig.replay_capacity = {self.replay_capacity} is smaller "
                             f"than one step of num_envs = {self.num_envs}")


@struct.dataclass
class Carry:
    """Everything a run needs to continue exactly: the unit of checkpointing."""

    agent: SACState  # the learner's state (of whichever off-policy learner)
    buffer: ReplayBuffer
    env_state: Any
    key: jax.Array
    env_steps: jax.Array  # transitions collected so far
    nstep: NStepWindow | None = None  # the last n steps of every env (LoopConfig.n_step > 1)


def fresh_carry(agent, loop: LoopConfig, k_agent, k_run, obs0, env_state) -> Carry:
    """A new run's carry: the agent's initial state, an empty replay whose rows are shaped like
    one observation ``obs0``, and (n-step returns) an empty window of every env's last steps.
    ``env_state`` None: the envs live outside the carry (CPU MuJoCo's, on the host)."""
    example = Transition(obs=obs0, action=jnp.zeros(agent.net.action_size), reward=jnp.float32(0),
                         next_obs=obs0, terminated=jnp.float32(0), truncated=jnp.float32(0))
    window = None
    if loop.n_step > 1:
        envs = jax.tree.map(lambda x: jnp.zeros((loop.num_envs, *jnp.shape(x)),
                                                jnp.asarray(x).dtype), example)
        window = NStepWindow.create(loop.n_step, envs)
        example = example.replace(discount=jnp.float32(0))
    return Carry(agent.init(k_agent), ReplayBuffer.create(loop.replay_capacity, example), env_state,
                 k_run, jnp.int32(0), window)


class LoopBase:
    """What :class:`run.Run` asks of every training loop besides ``init``/``prefill``/``epoch``:
    the device count, and the checkpoint layout (the carry as it is unless data-parallel)."""

    n_devices = 1

    def to_saved(self, carry):
        return carry

    def from_saved(self, carry):
        return carry


class Trainer(LoopBase):
    """Builds the jitted init / prefill / epoch of one configuration.

    ``devices``: None or one device runs the plain single-device loop; several run it
    data-parallel over a mesh of them (all of a multi-host runtime's devices included).
    """

    def __init__(self, env, episode_length: int, agent: SAC, loop: LoopConfig,
                 devices: Sequence | None = None, settings: str = "sac"):
        """``settings``: the TrainConfig field of the agent's settings, which errors name."""
        self.env = wrap_for_training(env, episode_length)
        if loop.store_held_action and not hasattr(env, "stored_action"):
            raise ValueError("LoopConfig.store_held_action needs an env with a start hold (the "
                             f"locust env); {type(env).__name__} has none")
        self.agent, self.loop, self.settings = agent, loop, settings
        self.n_devices = 1 if devices is None else len(devices)
        if self.n_devices == 1:
            self.init = jax.jit(self._init)
            self.prefill = jax.jit(self._prefill, donate_argnums=0)
            # a warm-started run refills its empty replay with the policy it continues
            self.prefill_policy = jax.jit(partial(self._prefill, uniform=False), donate_argnums=0)
            self.epoch = jax.jit(self._epoch, donate_argnums=0)
        else:
            self._build_sharded(devices)
        # the same run for several seeds at once (a sweep): every leaf gains a leading seed axis
        self.init_seeds = jax.jit(jax.vmap(self._init))
        self.prefill_seeds = jax.jit(jax.vmap(self._prefill), donate_argnums=0)
        self.epoch_seeds = jax.jit(jax.vmap(self._epoch), donate_argnums=0)

    def _build_sharded(self, devices: Sequence) -> None:
        n = self.n_devices
        parallel.check_divisible(n, **{"loop.num_envs": self.loop.num_envs,
                                       "loop.replay_capacity": self.loop.replay_capacity,
                                       f"{self.settings}.batch_size": self.agent.cfg.batch_size})
        self.mesh = parallel.make_mesh(devices)
        # the agent seen inside shard_map averages its gradients over the device axis
        self.local_agent = copy.copy(self.agent)
        self.local_agent.axis_name = parallel.AXIS
        like = jax.eval_shape(self._init, jax.random.PRNGKey(0))
        specs = parallel.carry_specs(like)
        self.shardings = parallel.carry_shardings(self.mesh, like)
        self.init = jax.jit(self._init, out_shardings=self.shardings)
        shard = partial(jax.shard_map, mesh=self.mesh, check_vma=False)
        self.prefill = jax.jit(shard(self._prefill_local, in_specs=(specs,), out_specs=specs),
                               donate_argnums=0)
        self.prefill_policy = jax.jit(shard(partial(self._prefill_local, uniform=False),
                                            in_specs=(specs,), out_specs=specs), donate_argnums=0)
        stats_spec = jax.sharding.PartitionSpec(None, parallel.AXIS)  # (steps, envs)
        epoch = shard(self._epoch_local, in_specs=(specs,),
                      out_specs=(specs, stats_spec, jax.sharding.PartitionSpec()))
        self.epoch = jax.jit(lambda c: _summarized(*epoch(c)), donate_argnums=0)
        self.to_saved = jax.jit(self._to_saved, out_shardings=self.shardings)
        self.from_saved = jax.jit(self._from_saved, out_shardings=self.shardings)

    # --- checkpoint layout: always the single-device ring order ------------------------------
    def _to_saved(self, carry: Carry) -> Carry:
        return carry.replace(buffer=parallel.buffer_to_canonical(carry.buffer, self.n_devices))

    def _from_saved(self, carry: Carry) -> Carry:
        return carry.replace(buffer=parallel.buffer_from_canonical(carry.buffer, self.n_devices))

    def _init(self, key) -> Carry:
        k_agent, k_env, k_run = jax.random.split(key, 3)
        env_state = self.env.reset(jax.random.split(k_env, self.loop.num_envs))
        return fresh_carry(self.agent, self.loop, k_agent, k_run, env_state.obs[0], env_state)

    def _collect(self, carry: Carry, explore_uniform: bool, axis_name: str | None = None):
        key, k_act = jax.random.split(carry.key)
        if axis_name is not None:  # the key is replicated: each device draws its own actions
            k_act = jax.random.fold_in(k_act, jax.lax.axis_index(axis_name))
        state = carry.env_state
        shape = (state.obs.shape[0], self.agent.net.action_size)
        if explore_uniform:
            action = jax.random.uniform(k_act, shape, minval=-1.0, maxval=1.0)
        else:
            action = self.agent.act(carry.agent, state.obs, k_act)
        stored = self.env.stored_action(state, action) if self.loop.store_held_action else action
        nstate = self.env.step(state, action)
        trunc = nstate.info["truncation"]
        tr = Transition(obs=state.obs, action=stored, reward=nstate.reward,
                        next_obs=nstate.info["last_obs"], terminated=nstate.done * (1.0 - trunc),
                        truncated=trunc)
        agent = carry.agent
        if self.agent.cfg.normalize_obs:
            agent = agent.replace(normalizer=agent.normalizer.update(state.obs, axis_name))
        stats = {"done": nstate.done, "return": nstate.info["episode_metrics"]["sum_reward"],
                 "reward": nstate.reward}
        for name in ("distance", "flipped", "settled"):
            if name in nstate.metrics:
                stats[name] = nstate.metrics[name]
        window, valid = carry.nstep, None
        if window is not None:  # the n-step transitions that start n - 1 steps back
            window, tr, valid = window.push(tr, self.agent.cfg.discount)
        buffer = carry.buffer
        if axis_name is None:
            buffer = buffer.insert(tr, valid)
        else:
            local = parallel.local_buffer(buffer, self.n_devices).insert(tr, valid)
            buffer = parallel.global_buffer(local, self.n_devices)
        carry = carry.replace(agent=agent, buffer=buffer, env_state=nstate, key=key,
                              env_steps=carry.env_steps + self.loop.num_envs, nstep=window)
        return carry, stats

    def _prefill(self, carry: Carry, axis_name: str | None = None, uniform: bool = True) -> Carry:
        def body(c, _):
            return self._collect(c, explore_uniform=uniform, axis_name=axis_name)[0], ()

        return jax.lax.scan(body, carry, None, length=self.loop.prefill_steps)[0]

    def _learn(self, carry: Carry, agent: SAC, axis_name: str | None = None):
        buffer = carry.buffer
        batch_size = self.agent.cfg.batch_size
        if axis_name is not None:
            buffer = parallel.local_buffer(buffer, self.n_devices)
            batch_size //= self.n_devices

        def body(state, key):
            k_batch, k_update = jax.random.split(key)
            if axis_name is not None:  # each device samples its own shard of the batch
                k_batch = jax.random.fold_in(k_batch, jax.lax.axis_index(axis_name))
            return agent.update(state, buffer.sample(k_batch, batch_size), k_update)

        key, *keys = jax.random.split(carry.key, self.loop.updates_per_step + 1)
        state, metrics = jax.lax.scan(body, carry.agent, jnp.stack(keys))
        return carry.replace(agent=state, key=key), jax.tree.map(jnp.mean, metrics)

    def _scan_epoch(self, carry: Carry, agent: SAC, axis_name: str | None):
        def body(c, _):
            c, stats = self._collect(c, explore_uniform=False, axis_name=axis_name)
            c, losses = self._learn(c, agent, axis_name)
            return c, (stats, losses)

        carry, (stats, losses) = jax.lax.scan(body, carry, None, length=self.loop.steps_per_epoch)
        return carry, stats, losses

    def _epoch(self, carry: Carry):
        return _summarized(*self._scan_epoch(carry, self.agent, None))

    def _prefill_local(self, carry: Carry, uniform: bool = True) -> Carry:
        return self._prefill(carry, parallel.AXIS, uniform)

    def _epoch_local(self, carry: Carry):
        return self._scan_epoch(carry, self.local_agent, parallel.AXIS)


def _summarized(carry: Carry, stats: dict, losses: dict):
    return carry, summarize(stats, losses)


def summarize(stats: dict, losses: dict) -> dict:
    """Epoch means: losses, reward per step, and per finished episode its return and end state."""
    done = stats["done"]
    n = jnp.sum(done)
    out = {k: jnp.mean(v) for k, v in losses.items()}
    out["reward_per_step"] = jnp.mean(stats["reward"])
    out["episodes"] = n
    for name in ("return", "distance", "flipped", "settled"):
        if name in stats:
            out[f"episode/{name}"] = jnp.where(n > 0, jnp.sum(stats[name] * done) / jnp.maximum(n, 1),
                                               jnp.nan)
    return out
