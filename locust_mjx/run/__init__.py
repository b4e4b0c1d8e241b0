"""Training runs: the typed training config and its presets (``config``), the run of a config
(``algos``), the run directory (``layout``), which policies a run keeps (``ranking``), the loop
over epochs and its bookkeeping (``run``, ``host_run`` over CPU MuJoCo envs), checkpoints for an
exact resume (``checkpoint``); and what works on runs: several runs in one program
(``sweep``), learners compared (``compare``), a run's kept policies chosen (``pick``) and its
time-to-target curve (``curve``).

May import: every subpackage but :mod:`locust_mjx.bench`.
"""
