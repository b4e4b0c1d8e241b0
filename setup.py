"""Package list for setuptools (the rest of the configuration is in pyproject.toml).

The robot's files stay in the top-level ``xml/`` and are installed as the data of the package
``locust_mjx._xml`` (locust_mjx.constants.XML_DIR finds either): pyproject.toml can either find
packages or list mapped ones, not both, so the found packages and the mapped one are joined here.
"""

from setuptools import find_packages, setup

setup(packages=[*find_packages(include=["locust_mjx*"]), "locust_mjx._xml"],
      package_dir={"locust_mjx._xml": "xml"})
