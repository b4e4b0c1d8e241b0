"""Train the jumping policy (SAC with the stage incentive mechanism).

    python train.py                      # a preset chosen for this machine (cpu or gpu)
    python train.py smoke                # CI-sized run: 8 envs, a few thousand steps
    python train.py gpu --loop.num-envs 8192 --run-dir runs/big
    python train.py gpu --resume runs/big     # continue from the latest checkpoint
    python train.py gpu --warm-start runs/big --run-dir runs/big2 --total-env-steps 200000000
                                         # continue the learner elsewhere (new replay)
    python train.py gpu --devices 2      # data-parallel on two of this host's GPUs
    python train.py gpu --distributed --run-dir /shared/run   # on every host (docs/scaling.md)
    python train.py smoke --algo ppo     # another learner: sac, jca-star, ddpg, a2c, ppo
    python train.py fast --sweep seed=0,1,2 --run-dir runs/seeds
                                         # three runs side by side in one program
    python train.py --help               # every option, with its documentation
"""

import sys

from locust_mjx.core.runtime import configure_cpu_runtime


def default_preset() -> str:
    import jax

    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def init_distributed() -> None:
    """Join a multi-host run, before anything asks JAX for its devices (importing the package
    may, and default_preset does). SLURM, Open MPI and the like are detected by JAX; elsewhere
    JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID name the cluster."""
    import os

    import jax

    counts = {name: int(os.environ[var]) for name, var in
              (("num_processes", "JAX_NUM_PROCESSES"), ("process_id", "JAX_PROCESS_ID"))
              if var in os.environ}
    jax.distributed.initialize(**counts)


def main() -> None:
    configure_cpu_runtime()
    args = sys.argv[1:]
    if "--distributed" in args:
        init_distributed()
    import tyro

    from locust_mjx.core.cli_help import readable_help, refusals_as_errors
    from locust_mjx.run.algos import make_run
    from locust_mjx.run.checkpoint import CheckpointError
    from locust_mjx.run.config import PRESETS
    from locust_mjx.run.sweep import Sweep, check_vmap, is_sweep

    if not args or args[0].startswith("-") and args[0] not in ("-h", "--help"):
        args = [default_preset(), *args]
    preset = args[0] if args and args[0] in PRESETS else "custom"
    readable_help()
    try:
        with refusals_as_errors():
            cfg = tyro.extras.overridable_config_cli(
                PRESETS, args=args, prog="train.py",
                description="Train the jumping policy from a preset. Every option of a preset, "
                            "with its documentation: python train.py PRESET --help (e.g. python "
                            "train.py smoke --help).")
        check_vmap(cfg)
        run = Sweep(cfg, preset) if is_sweep(cfg) else make_run(cfg, preset)
    except (FileExistsError, FileNotFoundError, ValueError) as err:
        # a user's mistake (a run directory that exists, a resume without a run, a bad value),
        # found before anything trains: the message names it and the fix; a traceback would
        # bury it (errors while training keep theirs)
        print(f"train.py: {err}", file=sys.stderr)
        sys.exit(2)
    try:
        run_dir = run.train()
    except CheckpointError as err:
        # a resume whose checkpoints this version cannot restore, found before any training
        print(f"train.py: {err}", file=sys.stderr)
        sys.exit(2)
    if isinstance(run, Sweep):
        print(f"sweep directory: {run_dir}  (each variant's exported policy in its policy/)")
    else:
        print(f"run directory: {run_dir}  (exported policy: {run_dir / 'policy'})")


if __name__ == "__main__":
    main()
