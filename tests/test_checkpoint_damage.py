"""A damaged checkpoint (its data or its metadata file truncated) is named, and the resume falls
back to the newest one that restores, saying so."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from locust_mjx.run.checkpoint import Checkpointer, CheckpointError


def carry(value: float) -> dict:
    return {"a": jnp.full(64, value), "b": jnp.full((8, 8), 2 * value)}


def two_checkpoints(tmp_path) -> Path:
    ckpt = Checkpointer(tmp_path / "checkpoints")
    ckpt.save(1, carry(1.0))
    ckpt.save(2, carry(2.0))
    ckpt.close()
    return tmp_path / "checkpoints"


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: max(1, path.stat().st_size // 3)])


def data_files(step_dir: Path) -> list[Path]:
    return [p for p in step_dir.rglob("*") if p.is_file() and "METADATA" not in p.name]


@pytest.mark.parametrize("which", ["data", "metadata"])
def test_a_truncated_checkpoint_falls_back_to_the_one_before(tmp_path, capsys, which):
    root = two_checkpoints(tmp_path)
    step_dir = root / "2"
    if which == "data":
        for f in data_files(step_dir):
            truncate(f)
    else:
        for f in step_dir.rglob("_METADATA"):
            truncate(f)
    step, restored = Checkpointer(root).restore_newest_complete(carry(0.0))
    assert step == 1
    np.testing.assert_array_equal(restored["a"], np.full(64, 1.0))
    err = capsys.readouterr().err
    assert "step 2" in err and "damaged" in err and "resuming from the checkpoint at step 1" in err


def test_none_restoring_is_one_error_that_names_each(tmp_path):
    root = two_checkpoints(tmp_path)
    for step in ("1", "2"):
        for f in data_files(root / step):
            truncate(f)
    with pytest.raises(CheckpointError, match="step 2 .*step 1"):
        Checkpointer(root).restore_newest_complete(carry(0.0))


def test_an_intact_newest_checkpoint_restores_silently(tmp_path, capsys):
    step, restored = Checkpointer(two_checkpoints(tmp_path)).restore_newest_complete(carry(0.0))
    assert step == 2 and float(restored["a"][0]) == 2.0
    assert capsys.readouterr().err == ""
