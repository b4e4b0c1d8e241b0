"""A batch of envs' ``mjx.Data`` under either MJX back end: JAX (``impl='jax'``) or Warp
(``impl='warp'``, NVIDIA GPUs, needs warp-lang).

Under JAX every field of a batch has a leading env axis, and ``jax.vmap`` over a one-env
function is all it takes. Warp keeps some fields once for the whole batch ("shared"): the
contact buffer (every world's contacts in one flat list, each tagged with its world) and the
sizes of its buffers. So a batch is stepped by a vmap whose axes are 0 for the per-env fields
and None for the shared ones, envs are selected field by field with the shared fields left
alone, and each env's contacts are found by their world tag (:func:`warp_touching`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from locust_mjx.constants import MJX_IMPLS as IMPLS
from locust_mjx.env import features as F

# Warp allocates contacts and constraint rows up front: contacts for all worlds together (one
# buffer the batch shares), rows per world. The buffer also takes the broadphase's candidate
# pairs, and Warp drops what does not fit: 24 a world overflowed during the hold once the legs'
# capsules collided, and 48 in a smoke run's flailing. The scene's geoms make 60 pairs that may
# collide (tests/test_batch.py counts them), so 64 hold every candidate; a pair's narrowphase
# can add more than one contact, which the scripted jump and the smoke runs never filled.
WARP_CONTACTS_PER_WORLD = 64


def require_impl(impl: str) -> None:
    """Raise a clear error for an unknown back end, or for Warp without warp-lang."""
    if impl not in IMPLS:
        raise ValueError(f"unknown MJX back end impl={impl!r}; choose one of {IMPLS}")
    if impl == "warp":
        try:
            import warp  # noqa: F401, PLC0415  (only the Warp back end needs it)
        except ImportError as err:
            raise ImportError("impl='warp' needs warp-lang (pip install warp-lang; MJX's Warp "
                              "back end is meant for NVIDIA GPUs): " + str(err)) from err


def put_model(model: mujoco.MjModel, impl: str):
    """The MJX model for ``impl``. Warp prints a warning from every step whose solver stops at
    its iteration cap; the scene's solver caps are a measured choice (xml/locust.xml, held to
    CPU MuJoCo by the tests) at which JAX stops silently, so those two warnings are switched
    off and Warp's buffer overflow warnings stay on."""
    mx = mjx.put_model(model, impl=impl)
    if impl != "warp":
        return mx
    from mujoco.mjx.third_party.mujoco_warp import OverflowType  # noqa: PLC0415  (Warp only)
    opt = mx.opt._impl  # noqa: SLF001  (Warp's own options are only on the impl)
    quiet = opt.warn_overflow & ~int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return mx.replace(opt=mx.opt.replace(_impl=opt.replace(warn_overflow=quiet)))


def warp_rows(model: mujoco.MjModel) -> int:
    """Constraint rows one world may need: 3 per connect, 4 per pyramidal contact, 1 per
    limited joint (all at once, an upper bound)."""
    return 3 * model.neq + 4 * WARP_CONTACTS_PER_WORLD + int(model.jnt_limited.sum())


def is_warp(data) -> bool:
    """Whether ``data`` is Warp's mjx.Data (an env's data of another kind, e.g. a probe env's
    arrays, is not)."""
    impl = getattr(data, "impl", None)
    return getattr(impl, "value", impl) == "warp"


def shared_leaves(data) -> list[bool]:
    """Per leaf of an mjx.Data (flattening order): True for the fields that Warp keeps once for
    all worlds, which a batch must not copy (none under JAX)."""
    if not is_warp(data):
        return [False] * len(jax.tree.leaves(data))
    from mujoco.mjx.warp import types as warp_types  # noqa: PLC0415  (Warp only)
    shared = {k for k, batched in warp_types._BATCH_DIM["Data"].items() if not batched}  # noqa: SLF001
    paths = jax.tree_util.tree_flatten_with_path(data)[0]
    return [getattr(path[-1], "name", None) in shared for path, _ in paths]


def make_one(model: mujoco.MjModel, mx, impl: str, worlds: int = 1):
    """One env's mjx.Data for ``impl``, its Warp buffers sized for a batch of ``worlds``."""
    if impl == "warp":
        return mjx.make_data(model, impl="warp", naconmax=WARP_CONTACTS_PER_WORLD * worlds,
                             njmax=warp_rows(model))
    return mjx.make_data(mx)


class WarpTemplate:
    """Fresh batches of Warp's mjx.Data: what ``mjx.make_data`` gives, for ``n`` envs. The
    one-env Data is read once per batch size (its contact buffer grows with the batch); a field
    that holds one value throughout is rebuilt with ``jnp.full`` where it is used, so that a
    jitted reset does not carry a copy of the contact buffer as a constant. (Under JAX the env
    makes its Data per env, in its vmapped reset.)"""

    def __init__(self, model: mujoco.MjModel, mx):
        self.model, self.mx = model, mx
        self._by_worlds: dict[int, tuple] = {}

    def _one(self, worlds: int):
        if worlds not in self._by_worlds:
            with jax.ensure_compile_time_eval():  # read once, also when first asked under jit
                data = make_one(self.model, self.mx, "warp", worlds)
            leaves, treedef = jax.tree.flatten(data)
            self._by_worlds[worlds] = ([_rebuilder(np.asarray(x)) for x in leaves], treedef,
                                       shared_leaves(data))
        return self._by_worlds[worlds]

    def batch(self, n: int):
        """A batch of ``n`` fresh envs' Data (shared fields once, the others with an env axis)."""
        rebuild, treedef, shared = self._one(n)
        leaves = []
        for make, is_shared in zip(rebuild, shared, strict=True):
            x = make()
            leaves.append(x if is_shared else jnp.broadcast_to(x, (n, *x.shape)))
        return treedef.unflatten(leaves)


def _rebuilder(a: np.ndarray):
    """A function giving ``a`` as a JAX array: ``jnp.full`` where it holds one value."""
    if a.size > 0 and bool(np.all(a == a.reshape(-1)[0])):
        return lambda: jnp.full(a.shape, a.reshape(-1)[0], a.dtype)
    return lambda: jnp.asarray(a)


def data_axes(data) -> list[int | None]:
    """vmap axes of a batch's Data leaves: 0, or None for Warp's shared fields."""
    return [None if shared else 0 for shared in shared_leaves(data)]


def vmap_over(fn, data, *args):
    """``fn(one_env_data, *one_env_args) -> Data`` over a batch: ``args`` are batched on axis 0.
    The vmap runs over the flat leaves, with the shared ones unmapped (vmap cannot take an axis
    tree of an mjx.Data itself)."""
    treedef, axes = jax.tree.structure(data), data_axes(data)
    leaf_fn = jax.vmap(lambda leaves, *a: jax.tree.leaves(fn(treedef.unflatten(leaves), *a)),
                       in_axes=(axes, *([0] * len(args))), out_axes=axes)
    return treedef.unflatten(leaf_fn(jax.tree.leaves(data), *args))


def select(mask, new, old):
    """Per env, ``new`` where ``mask`` (an (n,) bool array) holds, else ``old``; Warp's shared
    fields are taken from ``new`` (they describe the batch, not an env)."""
    new_leaves, treedef = jax.tree.flatten(new)
    out = []
    for a, b, shared in zip(new_leaves, jax.tree.leaves(old), shared_leaves(new), strict=True):
        if shared:
            out.append(a)
        else:
            m = jnp.reshape(mask, mask.shape + (1,) * (a.ndim - mask.ndim))
            out.append(jnp.where(m, a, b))
    return treedef.unflatten(out)


def warp_touching(data, n: int, frame: F.Frame):
    """(n, flags) :func:`locust_mjx.env.features.touching` of every env of a Warp batch of ``n``
    (under JAX each env reads its own contact arrays, in the env's one-env step)."""
    im = data._impl  # noqa: SLF001  (Warp's contact buffer is only on the impl)
    return flat_touching(im.contact__geom, im.contact__dist, im.contact__worldid,
                         jnp.reshape(im.nacon, (-1,))[0], n, frame)


def flat_touching(geom, dist, world, n_used, n: int, frame: F.Frame):
    """(n, flags) from one flat contact buffer for the batch (Warp's layout): of its contacts
    the first ``n_used`` are in use, contact i belongs to env ``world[i]``."""
    in_use, world = _in_use(dist, world, n_used, n)
    return _per_env_any(F.pair_hits(geom, dist, frame, jnp) & in_use[:, None], world, n)


def warp_hits(data, top_allowed, frame: F.Frame):
    """(n, 2) :func:`locust_mjx.env.features.hits` of every env of a Warp batch (``top_allowed``:
    one flag per env), from the flat contact buffer as :func:`flat_touching` reads it."""
    im = data._impl  # noqa: SLF001  (Warp's contact buffer is only on the impl)
    n = top_allowed.shape[0]
    in_use, world = _in_use(im.contact__dist, im.contact__worldid,
                            jnp.reshape(im.nacon, (-1,))[0], n)
    per_contact = jnp.append(top_allowed, True)[world]
    hit = F.contact_hits(im.contact__geom, im.contact__dist, im.contact__frame[:, 0, 2],
                         per_contact, frame, jnp) & in_use[:, None]
    return _per_env_any(hit, world, n)


def _in_use(dist, world, n_used, n: int):
    """Which slots of a flat contact buffer hold contacts, and each slot's env (unused slots
    get env ``n``, a segment that :func:`_per_env_any` drops)."""
    in_use = jnp.arange(dist.shape[0]) < n_used
    return in_use, jnp.where(in_use, world, n)


def _per_env_any(flags, world, n: int):
    """(n, columns) 1.0 where any contact of env i sets a column: a segment max over the world
    tags, linear in the contacts, so that a contact sets a flag of its own env only."""
    touched = jax.ops.segment_max(flags.astype(jnp.float32), world, num_segments=n + 1)
    return jnp.maximum(touched[:n], 0.0)  # segment_max gives -inf to a world without contacts
