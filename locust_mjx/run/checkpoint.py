"""Checkpoints of the full training state (orbax), for exact resume.

orbax writes each step into a temporary directory and renames it only when complete, so a run
killed mid-save leaves the previous checkpoint as the latest one.

Format versions (the ``format`` in each step's orbax metadata): 0, written with no format, held
the env state's ``hold_left`` only in runs with a hold (``EnvConfig.hold_steps`` > 0), so a run
without one saved no such leaf; 1 holds it in every run. A version-0 checkpoint restores into
this version's state: without a hold, its ``hold_left`` leaves are the fresh state's (0).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from locust_mjx.core.serialize import Format

FORMAT = Format("locust-mjx-checkpoint", 1, legacy={None: 0})
V0_WITHOUT = ("hold_left",)  # the dict keys whose leaves a version-0 run without a hold lacks


class _NoMissingMetadataWarning(logging.Filter):
    """orbax warns on every restore that a checkpoint written without its optional metadata file
    lacks it ("Metadata file does not exist"); nothing is wrong, and the line reads like an
    error on every resume. Other warnings pass."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "Metadata file does not exist" not in record.getMessage()


logging.getLogger("absl").addFilter(_NoMissingMetadataWarning())


def _layout(like, without: tuple[str, ...] = ()) -> dict[str, int]:
    """File key -> index among ``like``'s leaves, for a checkpoint of a state like ``like``
    written without the leaves under the dict keys ``without`` (an older version's state). A
    key is the leaf's position in the written state; zero-size leaves are not written (orbax
    refuses them; mjx.Data has several, such as ``act`` for a model without actuator state)."""
    leaves = jax.tree_util.tree_leaves_with_path(like)
    written = [i for i, (path, _) in enumerate(leaves)
               if not any(getattr(k, "key", None) in without for k in path)]
    return {str(n): i for n, i in enumerate(written) if jax.numpy.size(leaves[i][1]) > 0}


def _restore_target(leaf):
    """What orbax restores ``leaf`` as. An uncommitted array (the single-device loop's) is read
    into host memory, to be placed as a fresh one is: orbax's arrays come back committed to their
    device, a committed argument lowers with a sharding annotation, and so a resumed run's
    programs would miss the compilation-cache entries of the run that wrote the checkpoint. A
    NumPy leaf (the CPU MuJoCo envs' state, float64) is restored as NumPy, and stays so."""
    if isinstance(leaf, np.ndarray) or (isinstance(leaf, jax.Array) and not leaf.committed):
        return np.empty(leaf.shape, leaf.dtype)  # numpy target: orbax restores a numpy array
    return ocp.utils.to_shape_dtype_struct(leaf)


class CheckpointError(ValueError):
    """A checkpoint that does not fit this version's training state; the message names it."""


class Checkpointer:
    def __init__(self, directory: Path, max_to_keep: int = 3):
        options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
        # the one item's handler named up front: reading a step's metadata (its format) before
        # any restore would otherwise warn that orbax cannot read the item
        self.manager = ocp.CheckpointManager(Path(directory).resolve(), options=options,
                                             item_handlers=ocp.StandardCheckpointHandler())

    def save(self, step: int, carry) -> None:
        leaves = jax.tree.leaves(carry)
        items = {k: leaves[i] for k, i in _layout(carry).items()}
        self.manager.save(step, args=ocp.args.StandardSave(items),
                          custom_metadata={"format": FORMAT.tag})
        self.manager.wait_until_finished()

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def version(self, step: int) -> int:
        """The format version of the checkpoint at ``step``."""
        custom = getattr(self.manager.metadata(step), "custom_metadata", None) or {}
        return FORMAT.version_of(custom.get("format"), f"the checkpoint at step {step} in "
                                 f"{self.manager.directory}", CheckpointError)

    def restore(self, like, step: int | None = None):
        """Restore into the structure (and shardings) of ``like``, a freshly built carry."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.manager.directory}")
        leaves, treedef = jax.tree.flatten(like)
        layout = self._layout_of(step, like)
        abstract = {k: _restore_target(leaves[i]) for k, i in layout.items()}
        saved = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
        for k, i in layout.items():  # the others (zero-size, or an older version's missing) stay
            to_jax = isinstance(abstract[k], np.ndarray) and isinstance(leaves[i], jax.Array)
            leaves[i] = jax.numpy.asarray(saved[k]) if to_jax else saved[k]
        return jax.tree.unflatten(treedef, leaves)

    def restore_newest_complete(self, like) -> tuple[int, object]:
        """(step, carry) of the newest checkpoint that restores. A damaged one (a truncated data
        or metadata file, a killed copy) is named, and the one before it is tried, saying so; a
        checkpoint that does not fit this run (:class:`CheckpointError`) stops at once, since
        the older ones would not fit either."""
        steps = sorted(self.manager.all_steps(), reverse=True)
        if not steps:
            raise FileNotFoundError(f"no checkpoint in {self.manager.directory}")
        damaged = []
        for step in steps:
            try:
                carry = self.restore(like, step)
            except CheckpointError:
                raise
            except Exception as err:  # orbax, tensorstore and msgpack errors of a damaged file
                reason = (str(err).strip().splitlines() or [type(err).__name__])[0][:200]
                damaged.append(f"step {step} ({type(err).__name__}: {reason})")
                print(f"checkpoint at step {step} in {self.manager.directory} is damaged or "
                      f"incomplete ({type(err).__name__}: {reason})"
                      + ("; trying the one before it" if step != steps[-1] else ""),
                      file=sys.stderr, flush=True)
                continue
            if damaged:
                print(f"resuming from the checkpoint at step {step} instead", file=sys.stderr,
                      flush=True)
            return step, carry
        raise CheckpointError(f"no checkpoint in {self.manager.directory} restores: "
                              + "; ".join(damaged) + ". Start a new run, or (SAC, DDPG) one "
                              "from the learner snapshot with train.py --warm-start")

    def _layout_of(self, step: int, like) -> dict[str, int]:
        """The layout (:func:`_layout`) of the checkpoint at ``step``: this version's, or for
        version 0 the one its saved shapes match. Refuse, naming the first difference, one whose
        leaves are not this run's: written by another version of the training state (a new task
        field, say) or another configuration."""
        meta = ocp.StandardCheckpointer().metadata(Path(self.manager.directory) / str(step) / "default")
        saved = {k: tuple(v.shape) for k, v in getattr(meta, "item_metadata", meta).items()}
        leaves = jax.tree.leaves(like)
        layouts = [_layout(like)] + ([_layout(like, V0_WITHOUT)] if self.version(step) == 0 else [])
        for layout in layouts:
            if saved == {k: np.shape(leaves[i]) for k, i in layout.items()}:
                return layout
        expected = {k: np.shape(leaves[i]) for k, i in layouts[0].items()}
        diff = next(k for k in sorted(set(saved) | set(expected), key=int)
                     if saved.get(k) != expected.get(k))
        raise CheckpointError(
            f"the checkpoint at step {step} in {self.manager.directory} does not fit this run's "
            f"training state: {len(saved)} saved arrays against {len(expected)} expected, the "
            f"first difference at leaf {diff} (saved {saved.get(diff)}, expected "
            f"{expected.get(diff)}). It was written by another version of locust-mjx or another "
            "configuration: resume it with the version that wrote it, or (SAC, DDPG) start a new "
            "run from its learner snapshot with train.py --warm-start.")

    def close(self) -> None:
        self.manager.close()
