"""``python -m locust_mjx.bench``: the XLA:CPU flag and cache settings come before any JAX work."""

from locust_mjx.core.runtime import configure_cpu_runtime

configure_cpu_runtime()

import tyro  # noqa: E402

from locust_mjx.bench import BenchConfig, main  # noqa: E402

main(tyro.cli(BenchConfig))
