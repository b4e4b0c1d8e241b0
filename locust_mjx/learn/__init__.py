"""Learning: the networks and the observation normaliser, the learners' pure losses and
updates (``agents``) and their registry (``learners``), the replay, the training loops (the
off-policy ``training`` loop in MJX, ``host_loop`` over CPU MuJoCo envs, the on-policy
``onpolicy``), data parallelism across devices (``parallel``), learner snapshots
(``snapshot``), and exported policies (``policy``, and ``export`` to ONNX).

May import: :mod:`locust_mjx.constants`, :mod:`locust_mjx.core`, :mod:`locust_mjx.robot`,
:mod:`locust_mjx.env` (the loops step it). Never running or evaluation. ``policy`` and
``networks`` import nothing of training, so that eval.py loads a policy without it.
"""
