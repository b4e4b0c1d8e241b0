"""Train the jumping policy (SAC with the stage incentive mechanism).

    python train.py                      # a preset chosen for this machine (cpu or gpu)
    python train.py smoke                # CI-sized run: 8 envs, a few thousand steps
    python train.py gpu --loop.num-envs 8192 --run-dir runs/big
    python train.py gpu --resume runs/big     # continue from the latest checkpoint
    python train.py gpu --devices 2      # data-parallel on two of this host's GPUs
    python train.py gpu --distributed --run-dir /shared/run   # on every host (docs/scaling.md)
    python train.py smoke --algo ppo     # another learner: sac, jca-star, ddpg, a2c, ppo
    python train.py --help               # every option, with its documentation
"""

import sys

from locust_mjx.runtime import configure_cpu_runtime


def default_preset() -> str:
    import jax

    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def main() -> None:
    configure_cpu_runtime()
    args = sys.argv[1:]
    if "--distributed" in args:
        import jax

        # before anything asks JAX for its devices (importing the package may, and
        # default_preset does); the cluster is detected (SLURM, ...) or set by JAX_COORDINATOR_*
        jax.distributed.initialize()
    import tyro

    from locust_mjx.algos import make_run
    from locust_mjx.train_config import PRESETS

    if not args or args[0].startswith("-") and args[0] not in ("-h", "--help"):
        args = [default_preset(), *args]
    preset = args[0] if args and args[0] in PRESETS else "custom"
    cfg = tyro.extras.overridable_config_cli(PRESETS, args=args)
    run_dir = make_run(cfg, preset).train()
    print(f"run directory: {run_dir}  (exported policy: {run_dir / 'policy'})")


if __name__ == "__main__":
    main()
