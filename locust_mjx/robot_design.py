"""The hind-leg design the MJCF was built from (``tools/hindleg_design.json``)."""

from __future__ import annotations

import json

from locust_mjx.constants import PACKAGE_DIR
from locust_mjx.linkage import SixBar

DESIGN_JSON = PACKAGE_DIR.parent / "tools" / "hindleg_design.json"
DESIGN = json.loads(DESIGN_JSON.read_text())


def design_leg() -> SixBar:
    return SixBar(**{k: tuple(v) if isinstance(v, list) else v for k, v in DESIGN["leg"].items()})
