"""Measuring a policy: jump metrics of a trajectory (``metrics``), the replay of exported
policies in CPU MuJoCo on fixed tasks and reporting seeds (``evaluation``, the judge of every
reported table), the cheap MJX evaluation that training runs rank their policies by (``mjx``),
the aim correction (``aim``, fitted by ``aim_fit``), the robustness grid (``robustness``),
eval.py's command line (``cli``), its figures (``plots``), the 3D replay in a browser
(``html_scene``, ``html_view``, ``html_page``), and loading what runs and evaluations wrote for
the notebooks (``analysis``).

May import: :mod:`locust_mjx.constants`, :mod:`locust_mjx.core`, :mod:`locust_mjx.robot`,
:mod:`locust_mjx.env`, :mod:`locust_mjx.learn`. Never running.
"""
