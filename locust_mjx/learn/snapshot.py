"""Learner snapshots: an agent's whole state (networks, targets, optimiser moments, temperature,
observation normaliser, update count), without the replay buffer or the envs.

A checkpoint holds everything for an exact resume, but at the ``gpu`` preset its replay buffer is
about 2 GB: too large to bring back from a time-limited GPU job. The snapshot is a few MB. Every
checkpoint writes one to ``<run>/agent/``, and ``train.py --warm-start`` continues a run from it on
another machine or later. Only the replay buffer starts again, refilled by the
snapshot's own policy.

Format versions (``agent.json``'s ``format``): 1, the only one so far (first written as
``locust-mjx-agent-1``, read as version 1).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from locust_mjx.core.serialize import Format, read_format_json
from locust_mjx.learn.learners import REGISTRY

SNAPSHOT_DIR, PARAMS_NAME, META_NAME = "agent", "agent.msgpack", "agent.json"
FORMAT = Format("locust-mjx-agent", 1, legacy={"locust-mjx-agent-1": 1})


class SnapshotError(ValueError):
    """A learner snapshot that is missing, unreadable or made for another learner or network."""


def family(algo) -> str | None:
    """The snapshot family of ``algo``'s learner: learners of one family continue one another's
    states (jca-star is SAC on an env without SIM); None: it writes no snapshots."""
    entry = REGISTRY.get(algo)
    return None if entry is None else entry.snapshot


def snapshot_dir(path: Path) -> Path:
    """``path`` itself, or a run directory's ``agent/``."""
    path = Path(path)
    return path / SNAPSHOT_DIR if (path / SNAPSHOT_DIR / META_NAME).is_file() else path


def save_snapshot(directory: Path, state, *, algo: str, network: dict, progress: dict) -> Path:
    """Write ``state`` (an agent state pytree) and what it continues from (``progress``: epoch,
    env_steps, wall_s); the params file is replaced only once complete."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    # the epoch travels in both files, so that a save stopped between the two is caught on load
    payload = {"epoch": np.int64(progress["epoch"]), "state": jax.device_get(state)}
    meta = {"format": FORMAT.tag, "algo": algo, "network": network, **progress}
    for name, data in ((PARAMS_NAME, serialization.to_bytes(payload)),
                       (META_NAME, json.dumps(meta, indent=2).encode())):
        tmp = directory / (name + ".tmp")
        tmp.write_bytes(data)
        tmp.replace(directory / name)
    return directory


def read_meta(path: Path, *, algo: str, network: dict) -> dict:
    """The metadata of the snapshot at ``path``, checked against this run's learner and network
    (cheap: a run can be refused before it makes its directory)."""
    directory = snapshot_dir(path)
    meta_path = directory / META_NAME
    meta, _ = read_format_json(meta_path, directory / PARAMS_NAME, FORMAT, SnapshotError,
                               f"--warm-start {path} is not a learner snapshot, nor a run "
                               "directory with one")
    if family(meta.get("algo")) is None or family(meta.get("algo")) != family(algo):
        raise SnapshotError(f"{meta_path} holds a {meta.get('algo')!r} learner; this run's algo "
                            f"{algo!r} cannot continue it")
    network = json.loads(json.dumps(network))  # as the file holds it (tuples become lists)
    if meta.get("network") != network:
        raise SnapshotError(f"{meta_path}: network {meta.get('network')} differs from this run's "
                            f"{network} (observation/action sizes or hidden widths)")
    return meta


def load_snapshot(path: Path, like, *, algo: str, network: dict):
    """The snapshot at ``path`` restored into the structure of ``like`` (a fresh agent state of
    this run), and its metadata. Every mismatch is a :class:`SnapshotError` that names it."""
    meta = read_meta(path, algo=algo, network=network)
    params_path = snapshot_dir(path) / PARAMS_NAME
    template = {"epoch": np.int64(0), "state": jax.device_get(like)}
    try:
        payload = serialization.from_bytes(template, params_path.read_bytes())
    except Exception as err:  # msgpack and flax raise several kinds on a damaged file
        raise SnapshotError(f"{params_path} is corrupt or not this learner's state: {err}") from err
    if int(payload["epoch"]) != int(meta["epoch"]):
        raise SnapshotError(f"{params_path} is of epoch {int(payload['epoch'])} but its "
                            f"{META_NAME} says {meta['epoch']}: a save was interrupted")
    _check_shapes(like, payload["state"], params_path)
    return payload["state"], meta


def _check_shapes(like, state, params_path: Path) -> None:
    for (where, a), b in zip(jax.tree_util.tree_leaves_with_path(like), jax.tree.leaves(state),
                             strict=True):
        if np.shape(a) != np.shape(b):
            raise SnapshotError(f"{params_path}: {jax.tree_util.keystr(where)} has shape "
                                f"{np.shape(b)}, this run needs {np.shape(a)}")
