"""What every agent shares: the one optimiser step, and the data-parallel hooks.

An agent (SAC, DDPG, ...) plugs into :class:`locust_mjx.training.Trainer` through
``init(key) -> state`` (a pytree with ``.normalizer`` and ``.params.actor``),
``act(state, obs, key, deterministic=False)``, ``update(state, batch, key) -> (state, metrics)``
and ``cfg.batch_size`` / ``cfg.normalize_obs``. Built with ``axis_name``, an agent runs inside
``shard_map`` on one shard of the global batch: gradients and metrics are averaged over the
devices, so every device applies the same step to the same parameters.
"""

from __future__ import annotations

import jax
import optax


def pmean(tree, axis_name: str | None):
    """Mean over the devices of a data-parallel run (identity on one device)."""
    return tree if axis_name is None else jax.lax.pmean(tree, axis_name)


def apply_gradients(tx: optax.GradientTransformation, params, opt_state, grads,
                    axis_name: str | None = None):
    """The one optimiser step every network uses. With ``axis_name`` the gradients of the local
    shard are first averaged over devices: the mean of equal-sized shards' mean-loss gradients is
    the gradient of the global mean loss."""
    updates, opt_state = tx.update(pmean(grads, axis_name), opt_state, params)
    return optax.apply_updates(params, updates), opt_state
