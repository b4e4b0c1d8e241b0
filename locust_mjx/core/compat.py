"""Compatibility of brax 0.14's trainers with JAX >= 0.10.

brax 0.14.2 (the newest release) still calls ``jax.device_put_replicated``, which JAX 0.10
removed (google/brax#671, open), so its PPO and SAC stop with an AttributeError. JAX's migration
guide gives the replacement: put a stacked copy per device with a sharding over a device mesh.
:func:`ensure_device_put_replicated` installs that under the old name when it is missing, and
does nothing on a JAX that still has it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def device_put_replicated(tree, devices):
    """One copy of ``tree`` per device, stacked on a new leading axis sharded over ``devices``."""
    sharding = NamedSharding(Mesh(np.asarray(devices), ("d",)), PartitionSpec("d"))
    return jax.tree.map(lambda x: jax.device_put(jnp.stack([x] * len(devices)), sharding), tree)


def ensure_device_put_replicated() -> None:
    try:
        jax.device_put_replicated  # noqa: B018  (present up to JAX 0.9)
    except AttributeError:
        jax.device_put_replicated = device_put_replicated
