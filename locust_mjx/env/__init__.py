"""The jumping environment: its typed config (``config``), tasks (``tasks``, ``scene``), the
physics randomisation (``physics``), what the env reads and rewards (``features``, ``rewards``)
and one control step's logic (``episode``), written once for every simulator through ``xp``;
then the simulators: MJX (``locust_env``, over ``batch``), the CPU MuJoCo twin of one env
(``cpu_env``) and CPU MuJoCo for a batch of envs (``host_physics``, ``host_env``); the training
wrappers (``wrappers``) and probe environments with known answers (``probes``).

May import: :mod:`locust_mjx.constants`, :mod:`locust_mjx.core`, :mod:`locust_mjx.robot`.
Never learning, running or evaluation.
"""
