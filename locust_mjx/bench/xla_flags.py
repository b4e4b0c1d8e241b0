"""Our SAC's training throughput under XLA flags, one child process per variant.

XLA reads ``XLA_FLAGS`` once, when the backend starts, so a flag cannot change inside one
process: each variant runs the ``sac`` section (:func:`sac_rates.sac_section`) in a child
``python -m locust_mjx.bench.xla_flags`` with the flags appended to the parent's
``XLA_FLAGS``. ``baseline`` adds none, and runs in a child too, so every row pays the same start
and allocates GPU memory the same way (as it goes: the parent holds JAX's preallocation).
A variant is flag names without their leading dashes, joined by ``,``
(``xla_gpu_triton_gemm_any=true,xla_gpu_enable_latency_hiding_scheduler=true``). A child that
fails (XLA aborts on a flag it does not know) gives a row with ``failed`` and its last output.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from locust_mjx.bench import common
from locust_mjx.bench.config import SacBench
from locust_mjx.core.serialize import from_json, to_json


def variant_flags(variant: str) -> str:
    """``"a=1,b=2"`` -> ``"--a=1 --b=2"``; ``baseline`` -> ``""``."""
    if variant == "baseline":
        return ""
    names = variant.split(",")
    if any(not n or n.startswith("-") or " " in n for n in names):
        raise ValueError(f"xla flag variant {variant!r}: give flag names without dashes or spaces, "
                         "joined by ',' (e.g. xla_gpu_triton_gemm_any=true), or baseline")
    return " ".join(f"--{n}" for n in names)


def run_child(sac: SacBench, flags: str, compile_cache: bool, timeout_s: float) -> dict:
    # the parent already holds JAX's preallocated share of the GPU: the child allocates as it
    # goes, in what is left (baseline too, so the rows compare like with like)
    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {flags}".strip(),
           "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    return common.run_child("locust_mjx.bench.xla_flags",
                            {"sac": to_json(sac), "compile_cache": compile_cache}, env, timeout_s)


def xla_flags_section(sac: SacBench, variants: list[str], compile_cache: bool,
                      timeout_s: float = 900.0) -> list[dict]:
    if not variants:
        raise ValueError("--compiler-flag-variants is empty: name at least one (e.g. baseline)")
    flags = [(v, variant_flags(v)) for v in variants]  # all checked before any runs; repeats kept
    rows = []
    for name, extra in flags:
        row = {"variant": name, "flags": extra, **run_child(sac, extra, compile_cache, timeout_s)}
        rows.append(row)
        if "failed" in row:
            print(f"  xla {name:<40} failed: {row['failed']}", flush=True)
        else:
            print(f"  xla {name:<40} {row['env_steps_per_s']:>12,.0f} env steps/s", flush=True)
    first = rows[0].get("env_steps_per_s")
    for r in rows:
        if first and "env_steps_per_s" in r:
            r["speed_vs_first"] = r["env_steps_per_s"] / first
    return rows


def _child(spec_path: str, out_path: str) -> None:
    from locust_mjx.core.runtime import configure_cpu_runtime  # noqa: PLC0415

    configure_cpu_runtime()  # before JAX starts, as `python -m locust_mjx.bench` does
    import jax  # noqa: PLC0415

    from locust_mjx.bench.sac_rates import resolve, sac_section  # noqa: PLC0415

    spec = json.loads(Path(spec_path).read_text())
    if not spec["compile_cache"]:
        jax.config.update("jax_enable_compilation_cache", False)
    sac = from_json(SacBench, spec["sac"])
    row = sac_section(resolve(sac), sac.repeats)
    row["xla_flags_seen"] = os.environ.get("XLA_FLAGS", "")
    Path(out_path).write_text(json.dumps(row))


if __name__ == "__main__":
    _child(*sys.argv[1:])
