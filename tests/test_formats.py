"""Format versions of exported policies, learner snapshots and checkpoints: this version's files
name theirs, the shipped (older) files still load, and a newer file is refused naming the fix."""

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from locust_mjx.core.serialize import Format
from locust_mjx.evaluate.evaluation import env_config_of
from locust_mjx.learn import policy, snapshot
from locust_mjx.learn.policy import Policy, PolicyError
from locust_mjx.learn.snapshot import SnapshotError
from locust_mjx.run import checkpoint
from locust_mjx.run.checkpoint import Checkpointer, CheckpointError

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_POLICIES = sorted(p.parent for p in (ROOT / "results").rglob("policy*/policy.json"))
SHIPPED_AGENT = ROOT / "results" / "gpu_hold20_300m" / "agent"


def test_a_format_reads_its_versions_and_refuses_newer_ones():
    fmt = Format("thing", 2, legacy={"thing-1": 1, None: 0})
    assert fmt.tag == "thing/2"
    assert [fmt.version_of(t, "f", ValueError) for t in ("thing/2", "thing/1", "thing-1", None)] \
        == [2, 1, 1, 0]
    with pytest.raises(ValueError, match=r"f: format 'thing/3' is newer than this locust-mjx "
                       r"reads \(thing/2\): update locust-mjx"):
        fmt.version_of("thing/3", "f", ValueError)
    for other in ("other/1", "thing", "thing/x"):
        with pytest.raises(ValueError, match="expected 'thing/2' or an older version"):
            fmt.version_of(other, "f", ValueError)


@pytest.mark.parametrize("directory", SHIPPED_POLICIES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_policy_loads(directory):
    """The oldest (results/gpu_all) predate the hold, physics randomisation and target frame:
    their env configs take those fields' defaults."""
    loaded = Policy(directory)
    assert loaded.version == 1
    env_config_of(loaded)
    assert loaded(np.zeros((1, loaded.net.obs_size), np.float32)).shape == (1, 9)


def copy_with_format(src: Path, dst: Path, name: str, tag: str) -> Path:
    shutil.copytree(src, dst)
    meta = json.loads((dst / name).read_text())
    (dst / name).write_text(json.dumps({**meta, "format": tag}))
    return dst


def test_a_policy_of_a_newer_format_names_the_fix(tmp_path):
    newer = copy_with_format(SHIPPED_POLICIES[0], tmp_path / "p", policy.JSON_NAME,
                             "locust-mjx-policy/2")
    with pytest.raises(PolicyError, match="newer than this locust-mjx reads.*update locust-mjx"):
        Policy(newer)


def test_snapshots_read_the_first_spelling_and_write_the_versioned_one(tmp_path):
    shipped = json.loads((SHIPPED_AGENT / snapshot.META_NAME).read_text())
    assert shipped["format"] == "locust-mjx-agent-1"
    assert snapshot.read_meta(SHIPPED_AGENT, algo="sac", network=shipped["network"])["epoch"] == 730
    state, network = {"w": jnp.arange(3.0)}, {"obs_size": 2}
    snapshot.save_snapshot(tmp_path / "a", state, algo="sac", network=network,
                           progress={"epoch": 1, "env_steps": 8, "wall_s": 0.5})
    assert json.loads((tmp_path / "a" / snapshot.META_NAME).read_text())["format"] == "locust-mjx-agent/1"
    back, _ = snapshot.load_snapshot(tmp_path / "a", {"w": jnp.zeros(3)}, algo="sac", network=network)
    np.testing.assert_array_equal(back["w"], [0.0, 1.0, 2.0])
    newer = copy_with_format(tmp_path / "a", tmp_path / "b", snapshot.META_NAME, "locust-mjx-agent/2")
    with pytest.raises(SnapshotError, match="newer than this locust-mjx reads"):
        snapshot.read_meta(newer, algo="sac", network=network)


def state(hold_left=None):
    """A training state's shape in small: an env info dict with ``hold_left`` (or without it,
    as version 0 saved a run without a hold) between other leaves."""
    info = {"rng": jnp.arange(4, dtype=jnp.uint32), "stage": jnp.full(4, 2, jnp.int32)}
    if hold_left is not None:
        info["hold_left"] = jnp.full(4, hold_left, jnp.int32)
    return {"env": {"info": info, "obs": jnp.ones((4, 3))}, "key": jnp.arange(2.0)}


def write_version_0(directory: Path, step: int, tree) -> None:
    """A checkpoint as version 0 wrote it: leaves keyed by position, no format in its metadata."""
    manager = ocp.CheckpointManager(directory.resolve(), options=ocp.CheckpointManagerOptions(create=True))
    manager.save(step, args=ocp.args.StandardSave({str(i): x for i, x in enumerate(jax.tree.leaves(tree))}))
    manager.wait_until_finished()
    manager.close()


def test_checkpoints_name_their_format_and_version_0_restores(tmp_path):
    saved = Checkpointer(tmp_path / "now")
    saved.save(1, state(hold_left=3))
    assert saved.version(1) == checkpoint.FORMAT.version == 1
    back = Checkpointer(tmp_path / "now").restore(state(hold_left=0))
    assert back["env"]["info"]["hold_left"].tolist() == [3] * 4
    # version 0 of a run without a hold: no hold_left leaf, every later leaf one place earlier
    old = {"env": {"info": {"rng": jnp.arange(4, 8, dtype=jnp.uint32), "stage": jnp.ones(4, jnp.int32)},
                   "obs": jnp.full((4, 3), 5.0)}, "key": jnp.arange(2.0) + 1}
    write_version_0(tmp_path / "v0", 7, old)
    ckpt = Checkpointer(tmp_path / "v0")
    assert ckpt.version(7) == 0
    back = ckpt.restore(state(hold_left=0))
    assert back["env"]["info"]["hold_left"].tolist() == [0] * 4  # the fresh state's: no hold
    assert back["env"]["info"]["rng"].tolist() == [4, 5, 6, 7]
    np.testing.assert_array_equal(back["env"]["obs"], np.full((4, 3), 5.0))
    np.testing.assert_array_equal(back["key"], [1.0, 2.0])
    # version 0 of a run with a hold saved every leaf, as version 1 does
    write_version_0(tmp_path / "v0hold", 2, state(hold_left=9))
    back = Checkpointer(tmp_path / "v0hold").restore(state(hold_left=0))
    assert back["env"]["info"]["hold_left"].tolist() == [9] * 4


def test_a_checkpoint_of_a_newer_format_names_the_fix(tmp_path):
    manager = ocp.CheckpointManager((tmp_path / "c").resolve(),
                                    options=ocp.CheckpointManagerOptions(create=True))
    manager.save(1, args=ocp.args.StandardSave({"0": jnp.zeros(2)}),
                 custom_metadata={"format": "locust-mjx-checkpoint/2"})
    manager.wait_until_finished()
    manager.close()
    with pytest.raises(CheckpointError, match="newer than this locust-mjx reads"):
        Checkpointer(tmp_path / "c").restore_newest_complete({"a": jnp.zeros(2)})


def test_every_env_state_holds_hold_left_as_format_1_needs():
    """One state layout for runs with and without a hold: ``hold_left`` is 0 throughout without."""
    from locust_mjx.env.config import EnvConfig
    from locust_mjx.env.cpu_env import CpuLocustEnv

    twin = CpuLocustEnv(EnvConfig())
    twin.reset(jax.random.PRNGKey(0))
    for _ in range(2):
        assert int(twin.info["hold_left"]) == 0
        twin.step(np.zeros(9))
