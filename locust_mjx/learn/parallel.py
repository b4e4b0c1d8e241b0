"""Data parallelism across devices (and hosts): the mesh, how a training carry is laid out on
it, and the replay layout that makes checkpoints independent of the device count.

Envs and replay are split along their leading axis, one equal shard per device; parameters,
optimiser states, the normaliser and the counters are replicated (every device applies the same
device-averaged update). Each device's replay shard is its own ring buffer; its local slot ``j``
is slot ``j * D + d`` of the single-device ring (``d`` the device, ``D`` the device count), so
the D rings together fill exactly the slots one ring of the same capacity would. Checkpoints
hold that canonical single-device order, which is why a run saved on N devices resumes on M.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from locust_mjx.learn.replay import NStepWindow, ReplayBuffer

AXIS = "devices"


def pick_devices(count: int | None) -> list:
    """The first ``count`` devices of the (possibly multi-host) runtime; None: all of them."""
    devices = jax.devices()
    if count is None:
        return devices
    if not 1 <= count <= len(devices):
        raise ValueError(f"--devices {count}: this runtime has {len(devices)} device(s) "
                         f"({devices[0].platform})")
    return devices[:count]


def make_mesh(devices: Sequence) -> Mesh:
    return Mesh(np.asarray(devices), (AXIS,))


def check_divisible(n_devices: int, **sizes: int) -> None:
    """Every sharded size must split evenly, or the devices would hold unequal shards."""
    for name, size in sizes.items():
        if size % n_devices:
            raise ValueError(f"{name} = {size} is not divisible by the {n_devices} devices of a "
                             "data-parallel run")


def carry_specs(carry):
    """PartitionSpecs for a training carry: envs and replay rows split, everything else whole
    (an n-step window, ``(n, envs, ...)``, split along its envs)."""
    buffer = ReplayBuffer(data=P(AXIS), insert_at=P(), size=P())
    nstep = None if carry.nstep is None else NStepWindow(steps=P(None, AXIS), filled=P())
    return carry.replace(agent=P(), buffer=buffer, env_state=P(AXIS), key=P(), env_steps=P(),
                         nstep=nstep)


def carry_shardings(mesh: Mesh, carry):
    specs = carry_specs(carry)
    return jax.tree.map(lambda spec: NamedSharding(mesh, spec), specs,
                        is_leaf=lambda x: isinstance(x, P))


def local_buffer(buffer: ReplayBuffer, n_devices: int) -> ReplayBuffer:
    """Inside ``shard_map``: this device's ring (its counters in local slots)."""
    return buffer.replace(insert_at=buffer.insert_at // n_devices, size=buffer.size // n_devices)


def global_buffer(buffer: ReplayBuffer, n_devices: int) -> ReplayBuffer:
    """Inside ``shard_map``: back to the counters of the equivalent single-device ring."""
    return buffer.replace(insert_at=buffer.insert_at * n_devices, size=buffer.size * n_devices)


def _permute_rows(x, n_devices: int, to_canonical: bool):
    rows = x.shape[0]
    if to_canonical:  # device-major (D, C/D) -> slot-major (C/D, D)
        return jnp.swapaxes(x.reshape(n_devices, rows // n_devices, *x.shape[1:]), 0, 1).reshape(x.shape)
    return jnp.swapaxes(x.reshape(rows // n_devices, n_devices, *x.shape[1:]), 0, 1).reshape(x.shape)


def buffer_to_canonical(buffer: ReplayBuffer, n_devices: int) -> ReplayBuffer:
    """Device shards -> the single-device ring's row order (what checkpoints hold)."""
    return buffer.replace(data=jax.tree.map(lambda x: _permute_rows(x, n_devices, True), buffer.data))


def buffer_from_canonical(buffer: ReplayBuffer, n_devices: int) -> ReplayBuffer:
    return buffer.replace(data=jax.tree.map(lambda x: _permute_rows(x, n_devices, False), buffer.data))
