"""Checkpoints of the full training state (orbax), for exact resume.

orbax writes each step into a temporary directory and renames it only when complete, so a run
killed mid-save leaves the previous checkpoint as the latest one.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp


class _NoMissingMetadataWarning(logging.Filter):
    """orbax warns on every restore that a checkpoint written without its optional metadata file
    lacks it ("Metadata file does not exist"); nothing is wrong, and the line reads like an
    error on every resume. Other warnings pass."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "Metadata file does not exist" not in record.getMessage()


logging.getLogger("absl").addFilter(_NoMissingMetadataWarning())


def _nonempty_leaves(tree) -> dict:
    """The leaves of a pytree keyed by position, without zero-size arrays (orbax refuses them;
    mjx.Data has several, such as ``act`` for a model without actuator state)."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if jax.numpy.size(x) > 0}


def _restore_target(leaf):
    """What orbax restores ``leaf`` as. An uncommitted array (the single-device loop's) is read
    into host memory, to be placed as a fresh one is: orbax's arrays come back committed to their
    device, a committed argument lowers with a sharding annotation, and so a resumed run's
    programs would miss the compilation-cache entries of the run that wrote the checkpoint."""
    if isinstance(leaf, jax.Array) and not leaf.committed:
        return np.empty(leaf.shape, leaf.dtype)  # numpy target: orbax restores a numpy array
    return ocp.utils.to_shape_dtype_struct(leaf)


class CheckpointError(ValueError):
    """A checkpoint that does not fit this version's training state; the message names it."""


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
        abstract = {k: _restore_target(x) for k, x in _nonempty_leaves(like).items()}
        self._check_fits(step, abstract)
        saved = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
        saved = {k: jax.numpy.asarray(x) if isinstance(abstract[k], np.ndarray) else x
                 for k, x in saved.items()}
        leaves, treedef = jax.tree.flatten(like)
        return jax.tree.unflatten(treedef, [saved.get(str(i), leaf) for i, leaf in enumerate(leaves)])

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

    def _check_fits(self, step: int, abstract: dict) -> None:
        """Refuse, naming the first difference, a checkpoint whose leaves (keyed by position)
        are not this run's: one written by another version of the training state (a new task
        field, say) or another configuration."""
        meta = ocp.StandardCheckpointer().metadata(Path(self.manager.directory) / str(step) / "default")
        saved = {k: tuple(v.shape) for k, v in getattr(meta, "item_metadata", meta).items()}
        expected = {k: tuple(v.shape) for k, v in abstract.items()}
        if saved == expected:
            return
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
