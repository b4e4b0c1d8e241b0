"""Checkpoints of the full training state (orbax), for exact resume.

orbax writes each step into a temporary directory and renames it only when complete, so a run
killed mid-save leaves the previous checkpoint as the latest one.
"""

from __future__ import annotations

from pathlib import Path

import jax
import orbax.checkpoint as ocp


def _nonempty_leaves(tree) -> dict:
    """The leaves of a pytree keyed by position, without zero-size arrays (orbax refuses them;
    mjx.Data has several, such as ``act`` for a model without actuator state)."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if jax.numpy.size(x) > 0}


class Checkpointer:
    def __init__(self, directory: Path, max_to_keep: int = 3):
        options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
        self.manager = ocp.CheckpointManager(Path(directory).resolve(), options=options)

    def save(self, step: int, carry) -> None:
        self.manager.save(step, args=ocp.args.StandardSave(_nonempty_leaves(carry)))
        self.manager.wait_until_finished()

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, like, step: int | None = None):
        """Restore into the structure (and shardings) of ``like``, a freshly built carry."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.manager.directory}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _nonempty_leaves(like))
        saved = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
        leaves, treedef = jax.tree.flatten(like)
        return jax.tree.unflatten(treedef, [saved.get(str(i), leaf) for i, leaf in enumerate(leaves)])

    def close(self) -> None:
        self.manager.close()
