"""Timing and size helpers shared by the sections."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from locust_mjx.env.host_physics import usable_cores

CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
_cache_hits = [0]


def _count_cache_hits(event: str, **_) -> None:
    if event == CACHE_HIT_EVENT:
        _cache_hits[0] += 1


jax.monitoring.register_event_listener(_count_cache_hits)


def cache_hits() -> int:
    """Programs this process has loaded from JAX's persistent compilation cache so far."""
    return _cache_hits[0]


def aot_compile(jitted, *args) -> tuple[Callable, float]:
    """The compiled executable and the seconds that lowering and compiling took."""
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def best_seconds(call: Callable[[], object], repeats: int) -> float:
    """Best wall time of ``repeats`` calls, each waited for on the device."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(call())
        best = min(best, time.perf_counter() - t0)
    return float(best)


def impl_rows(impls: list[str], row: Callable[[str], dict], show: Callable[[dict], None],
              ratios: dict[str, str]) -> list[dict]:
    """``row(impl)`` for each MJX implementation, each printed by ``show`` as it comes. The
    first is the reference: its failure raises. A later one that fails (e.g. Warp without
    warp-lang) is a row ``{"impl", "failed"}`` that says why. Each ``ratios`` entry (output key:
    rate key) is a row's rate over the first's, None for a failed row."""
    rows = [row(impls[0])]
    show(rows[0])
    for impl in impls[1:]:
        try:
            rows.append(row(impl))
        except Exception as err:  # noqa: BLE001  (a back end that fails is an answer: say why)
            rows.append({"impl": impl, "failed": f"{type(err).__name__}: {err}"})
        show(rows[-1])
    for r in rows:
        for out, rate in ratios.items():
            r[out] = r[rate] / rows[0][rate] if "failed" not in r else None
    return rows


def bytes_in_use() -> int | None:
    """Bytes the first device's allocator holds, where the backend reports it (GPU, not CPU)."""
    stats = jax.devices()[0].memory_stats()
    return None if not stats else int(stats.get("bytes_in_use", 0))


def peak_bytes_in_use() -> int | None:
    stats = jax.devices()[0].memory_stats()
    return None if not stats or "peak_bytes_in_use" not in stats else int(stats["peak_bytes_in_use"])


def tree_bytes(tree) -> int:
    """Bytes of every array (or ShapeDtypeStruct) leaf of a pytree."""
    return int(sum(np.prod(x.shape, dtype=np.int64) * np.dtype(x.dtype).itemsize
                   for x in jax.tree.leaves(tree)))


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} x {usable_cores()}"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} x {usable_cores()}"


def run_child(module: str, spec: dict, env: dict, timeout_s: float) -> dict:
    """One benchmark row measured in a child process: ``python -m module SPEC OUT`` with the
    environment ``env``, ``spec`` handed over as JSON, the row read back from ``OUT``; a row
    ``{"failed": why}`` where the child timed out, failed or wrote nothing."""
    with tempfile.TemporaryDirectory() as tmp:
        spec_path, out = Path(tmp) / "spec.json", Path(tmp) / "row.json"
        spec_path.write_text(json.dumps(spec))
        try:
            proc = subprocess.run([sys.executable, "-m", module, str(spec_path), str(out)], env=env,
                                  capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return {"failed": f"no result within {timeout_s:.0f} s"}
        if proc.returncode != 0 or not out.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            return {"failed": f"exit {proc.returncode}: " + " | ".join(tail)}
        return json.loads(out.read_text())
