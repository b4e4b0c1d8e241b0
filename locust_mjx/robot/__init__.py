"""The robot itself, apart from any task: facts read off the compiled model (``model``), the
hind leg's six-bar design and kinematics (``design``, ``linkage``), hand-written controllers
that need no learning (``scripted``), and offscreen pictures (``render``). The MJCF lives in
the top-level ``xml/`` (installed as package data; :data:`locust_mjx.constants.XML_DIR`).

May import: :mod:`locust_mjx.constants`, :mod:`locust_mjx.core`.
"""
