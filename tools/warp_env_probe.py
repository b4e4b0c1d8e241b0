"""Can the env's per-env obstacle and contact reading work on MJX's Warp backend? A check.

The env (locust_mjx.env) gives each env its own obstacle size by vmapping over ``geom_size``
(scene.with_box_size) and reads each env's contacts from the JAX layout. This script rests the
robot on a box of a different height in each of ``--worlds`` worlds, steps ``--steps`` physics
steps under ``impl='jax'`` and ``impl='warp'`` with the same vmapped per-world ``geom_size``, and
prints the torso heights (each should sit as far above its own box top as in the others, and
the two back ends should agree), then Warp's contact layout: one flat buffer for the whole batch,
each contact tagged with its world. It exits 1 where the back ends disagree. It needs warp-lang
(on a CPU, with its CPU kernel compiler, warp-clang); docs/performance.md says what it found.

    PYTHONPATH=<unpacked warp-lang wheel> python tools/warp_env_probe.py
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from locust_mjx import constants as C
from locust_mjx import scene
from locust_mjx.bench import backend as B

BOX_HALF_XY = 0.15  # wide enough that every foot stands on the box


def rest_on_boxes(impl: str, half_z: jnp.ndarray, steps: int):
    """The batch after ``steps`` physics steps, world i on a box of half height half_z[i]."""
    model = scene.load_model(C.SCENE_XML)
    n, box = len(half_z), scene.obstacle_geom_id(model)
    obstacle, _ = scene.mocap_ids(model)
    mx, one = B.put(model, impl, worlds=n)
    treedef = jax.tree.structure(one)
    axes = [None if shared else 0 for shared in B.shared_leaves(one)]
    many = B.batch(one, n, jax.random.PRNGKey(0))
    many = many.replace(qvel=jnp.zeros_like(many.qvel))  # at rest: no velocity noise
    q0 = many.qpos[0]
    box_pos = jnp.stack([jnp.full(n, q0[0]), jnp.full(n, q0[1]), half_z], axis=1)
    many = many.replace(qpos=many.qpos.at[:, 2].add(2 * half_z + 0.005),
                        mocap_pos=many.mocap_pos.at[:, obstacle].set(box_pos))

    def step(leaves, hz):
        m = scene.with_box_size(mx, box, jnp.array([BOX_HALF_XY, BOX_HALF_XY, 0.0]).at[2].set(hz))
        return jax.tree.leaves(mjx.step(m, treedef.unflatten(leaves)))

    run = jax.jit(jax.vmap(step, in_axes=(axes, 0), out_axes=axes))
    leaves = jax.tree.leaves(many)
    for _ in range(steps):
        leaves = run(leaves, half_z)
    return treedef.unflatten(leaves)


def main() -> int:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("--worlds", type=int, default=4)
    top.add_argument("--steps", type=int, default=300)
    args = top.parse_args()
    half_z = jnp.linspace(0.02, 0.08, args.worlds)
    above = {}
    for impl in ("jax", "warp"):
        out = rest_on_boxes(impl, half_z, args.steps)
        z = np.asarray(out.qpos[:, 2])
        above[impl] = z - 2 * np.asarray(half_z)
        print(f"{impl:5s} torso z (m): {np.round(z, 4)}  above its box top: {np.round(above[impl], 4)}")
        if impl == "warp":
            im = out._impl  # noqa: SLF001  (Warp's contact buffer is only on the impl)
            nacon = int(np.asarray(im.nacon).reshape(-1)[0])
            print(f"warp contacts: one buffer of {np.asarray(im.contact__dist).shape[0]} for the "
                  f"batch, {nacon} in use; worlds of those: "
                  f"{np.asarray(im.contact__worldid)[:nacon].tolist()}")
    gap = float(np.max(np.abs(above["jax"] - above["warp"])))
    spread = float(np.ptp(above["warp"]))
    print(f"largest jax/warp difference {1e3 * gap:.3f} mm, spread across worlds (warp) "
          f"{1e3 * spread:.3f} mm")
    return 0 if gap < 1e-3 and spread < 1e-3 else 1


if __name__ == "__main__":
    sys.exit(main())
