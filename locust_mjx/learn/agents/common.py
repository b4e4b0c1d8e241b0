"""What every agent shares: the one optimiser step, and the data-parallel hooks.

An agent (SAC, DDPG, ...) plugs into :class:`locust_mjx.learn.training.Trainer` through
``init(key) -> state`` (a pytree with ``.normalizer`` and ``.params.actor``, and
``.params.actor_ema`` where the agent keeps a moving average of its actor to evaluate and
export: :func:`policy_state`), ``act(state, obs, key, deterministic=False)``,
``update(state, batch, key) -> (state, metrics)`` and ``cfg.batch_size`` / ``cfg.normalize_obs``.
Built with ``axis_name``, an agent runs inside ``shard_map`` on one shard of the global batch:
gradients and metrics are averaged over the devices, so every device applies the same step to
the same parameters.
"""

from __future__ import annotations

import jax
import optax


def policy_state(state):
    """``state`` with the actor that evaluation and export use as ``params.actor``: the moving
    average where the agent keeps one (``params.actor_ema``: SAC's ``ema_decay``), else
    ``state`` itself."""
    ema = getattr(state.params, "actor_ema", None)
    return state if ema is None else state.replace(params=state.params.replace(actor=ema))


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


def clipped_adam(learning_rate: float, max_grad_norm: float) -> optax.GradientTransformation:
    """Adam after clipping the gradient's global norm: every network's optimiser."""
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(learning_rate))


_RULES = {"unit": (lambda v: 0.0 < v <= 1.0, "must lie in (0, 1]"),
          "closed_unit": (lambda v: 0.0 <= v <= 1.0, "must lie in [0, 1]"),
          "positive": (lambda v: v > 0, "must be positive"),
          "nonnegative": (lambda v: v >= 0, "must be >= 0")}


def check_fields(cfg, **fields: tuple[str, ...]) -> None:
    """Raise a ValueError naming the first field of ``cfg`` that breaks its rule; the keywords
    are rule names (unit, closed_unit, positive, nonnegative), each with its field names."""
    for rule, names in fields.items():
        ok, says = _RULES[rule]
        for name in names:
            value = getattr(cfg, name)
            if not ok(value):
                raise ValueError(f"{type(cfg).__name__}.{name} = {value} {says}")
