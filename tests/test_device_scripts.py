"""The device-tool scripts refuse what they cannot do, by name, before any work (the GPU path
itself runs only through the device tool; docs/performance.md and docs/training.md)."""

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(script, *args, cwd, env=None):
    return subprocess.run(["bash", str(ROOT / "tools" / script), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60, env=env)


def test_device_warp_names_a_missing_piece_and_an_unknown_command(tmp_path):
    unknown = run("device_warp.sh", "unpack", cwd=tmp_path)
    assert unknown.returncode == 2 and "unknown command unpack" in unknown.stderr
    missing = run("device_warp.sh", "stage", "3", cwd=tmp_path)
    assert missing.returncode == 2 and "piece 3 was not carried (carry .wp3)" in missing.stderr
    no_out = run("device_warp.sh", "bench", "2", cwd=tmp_path,
                 env={k: v for k, v in os.environ.items() if k != "OUT"})
    assert no_out.returncode != 0 and "OUT" in no_out.stderr


def test_device_train_needs_wheels_or_an_earlier_install(tmp_path):
    env = {**os.environ, "OUT": str(tmp_path / "out"), "DEVICE_SITE": str(tmp_path / "site")}
    proc = run("device_train.sh", str(tmp_path / "run"), "1", cwd=tmp_path, env=env)
    assert proc.returncode == 2 and "no .whl/*.whl carried" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_device_train_on_warp_needs_warp_lang_unpacked(tmp_path):
    (tmp_path / "site").mkdir()
    env = {**os.environ, "OUT": str(tmp_path / "out"), "DEVICE_SITE": str(tmp_path / "site"),
           "DEVICE_WARP_SITE": str(tmp_path / "wsite")}
    proc = run("device_train.sh", str(tmp_path / "run"), "1", "gpu", "--env.impl", "warp",
               cwd=tmp_path, env=env)
    assert proc.returncode == 2 and "--env.impl warp needs warp-lang in" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_device_train_pack_repacks_the_largest_wheels(tmp_path):
    """pack turns .whl/tensorstore-*.whl into an xz tarball of its contents (the original moves
    to .wpcache/) and reports what a call would carry against the limit."""
    import zipfile  # noqa: PLC0415

    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / ".whl").mkdir()
    wheel = tmp_path / ".whl" / "tensorstore-0.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        z.writestr("tensorstore/__init__.py", "VERSION = 0\n")
    (tmp_path / ".whl" / "tyro-0.0-py3-none-any.whl").write_bytes(b"kept as it is")
    proc = run("device_train.sh", "pack", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "bytes with the working tree (limit 64000000)" in proc.stdout
    packed = tmp_path / ".whl" / "tensorstore-0.0-py3-none-any.whl.tar.xz"
    assert packed.exists() and not wheel.exists()
    assert (tmp_path / ".wpcache" / wheel.name).exists()
    assert (tmp_path / ".whl" / "tyro-0.0-py3-none-any.whl").exists()
    import tarfile  # noqa: PLC0415

    with tarfile.open(packed) as t:
        assert "./tensorstore/__init__.py" in t.getnames()
