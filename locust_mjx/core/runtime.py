"""Process-level JAX settings that must be made before JAX starts.

``configure_cpu_runtime`` appends the XLA:CPU flag that avoids a hang of vmapped ``mjx.step`` on
small CPUs (seen with jax 0.10.2 on 2 cores at a few hundred envs; docs/performance.md) to any
``XLA_FLAGS`` the user set, and turns on JAX's persistent compilation cache.
"""

from __future__ import annotations

import os
from pathlib import Path

CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
DEFAULT_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "locust_mjx" / "jax"


def configure_cpu_runtime(cache_dir: str | os.PathLike | None = None) -> None:
    """Set the XLA:CPU flag and the compilation cache; call before the first JAX computation."""
    flags = os.environ.get("XLA_FLAGS", "")
    if CPU_SCHEDULER_FLAG not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_SCHEDULER_FLAG}".strip()
    import jax  # noqa: PLC0415  (imported after the flag is in the environment)

    cache = Path(cache_dir or os.environ.get("LOCUST_MJX_JAX_CACHE", DEFAULT_CACHE))
    cache.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
