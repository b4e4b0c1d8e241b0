"""What every part of the package leans on and that knows nothing of the robot: JSON round
trips of the config dataclasses (``serialize``), process-level JAX settings made before JAX
starts (``runtime``), the brax/JAX compatibility shim (``compat``) and command-line help that
reads as prose (``cli_help``).

May import: nothing of locust_mjx but :mod:`locust_mjx.constants`.
"""
