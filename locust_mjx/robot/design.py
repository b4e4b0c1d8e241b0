"""The hind-leg design the MJCF was built from (``xml/hindleg_design.json``, installed as package data)."""

from __future__ import annotations

import json

from locust_mjx.constants import XML_DIR
from locust_mjx.robot.linkage import SixBar

DESIGN_JSON = XML_DIR / "hindleg_design.json"
DESIGN = json.loads(DESIGN_JSON.read_text())


def design_leg() -> SixBar:
    return SixBar(**{k: tuple(v) if isinstance(v, list) else v for k, v in DESIGN["leg"].items()})
