"""Replay a trained policy in CPU MuJoCo and measure the jump.

    python eval.py RUN_OR_POLICY_DIR                            # over, 50 cm, 3 seeds
    python eval.py POLICY --types over down up --distances 0.4 0.5 0.6 0.7 --seeds 10 \\
        --json results.json
    python eval.py POLICY --help                                # every option

Prints a table per (type, distance); --json writes every episode and the summary.
"""

import sys

from locust_mjx.core.runtime import configure_cpu_runtime


def main() -> None:
    configure_cpu_runtime()  # before the package imports JAX (run_command repeats it harmlessly)
    from locust_mjx.core.cli_help import run_command
    from locust_mjx.evaluate.cli import EvalConfig, run

    sys.exit(run_command(EvalConfig, run))


if __name__ == "__main__":
    main()
