"""Every path and MJCF name the package uses, in one place.

Actuator order (the action vector, 9 values in [-1, 1]):

=====  ============  ==========================================
index  actuator      drives
=====  ============  ==========================================
0      fore0_l1      front-left forelimb, link 1 at the body
1      fore0_l2      front-left forelimb, link 2 at the knee
2      fore1_l1      front-right forelimb, link 1
3      fore1_l2      front-right forelimb, link 2
4      fore2_l1      middle-left forelimb, link 1
5      fore2_l2      middle-left forelimb, link 2
6      fore3_l1      middle-right forelimb, link 1
7      fore3_l2      middle-right forelimb, link 2
8      femur         both hindlimbs (the one active six-bar joint F)
=====  ============  ==========================================

Each actuator is named after the hinge it drives.
"""

from __future__ import annotations

from pathlib import Path


def _xml_dir() -> Path:
    """The robot's MJCF and design data: the package data that setup.py installs as
    ``locust_mjx/_xml`` in a regular install, else (the source tree, an editable install) the
    top-level ``xml/`` they are installed from. Not importlib.resources, which would need an
    ``__init__.py`` in ``xml/``: one there shadows the standard library's ``xml`` wherever the
    repository's root is on ``sys.path`` (``python train.py``, ``python -m pytest``)."""
    package = Path(__file__).resolve().parent
    installed = package / "_xml"
    return installed if installed.is_dir() else package.parent / "xml"


XML_DIR = _xml_dir()
ROBOT_XML = XML_DIR / "locust.xml"
SCENE_XML = XML_DIR / "scene.xml"
MJX_IMPLS = ("jax", "warp")  # MJX's physics back ends (EnvConfig.impl; Warp needs warp-lang)
TARGET_FRAMES = ("world", "heading")  # frames of the observation's target (EnvConfig.target_frame)
HOLD_TARGETS = ("home", "start")  # where the start's hold drives the joints (EnvConfig.hold_target)

TORSO = "torso"
FORELIMBS = ("fore0", "fore1", "fore2", "fore3")  # front-left, front-right, mid-left, mid-right
SIDES = ("l", "r")

FORE_JOINTS = tuple(f"{leg}_{link}" for leg in FORELIMBS for link in ("l1", "l2"))
FEMUR = "femur"
ACTUATORS = (*FORE_JOINTS, FEMUR)
ACTUATED_JOINTS = ACTUATORS
NUM_ACTUATORS = len(ACTUATORS)
FORE_ACTUATOR_IDS = tuple(range(8))
HIND_ACTUATOR_ID = 8

# The hindlimb: a Stephenson six-bar per side, both sides driven by one femur body.
# Tree: torso -> femur -> extensor_s -> tibia_s -> tarsus_s, and torso -> flexor_s, torso -> coxa_s;
# the loops close with connect equalities flexor_s-extensor_s (point B) and coxa_s-tibia_s (D).
HIND_LINKS = ("extensor", "tibia", "flexor", "coxa")
HIND_BODIES = (FEMUR, *(f"{link}_{s}" for s in SIDES for link in (*HIND_LINKS, "tarsus")))
HIND_PASSIVE_JOINTS = tuple(f"{link}_{s}" for s in SIDES for link in HIND_LINKS)
TARSUS_JOINTS = tuple(f"tarsus_{s}" for s in SIDES)
LOOP_EQUALITIES = tuple(f"loop_{pt}_{s}" for s in SIDES for pt in ("b", "d"))

HIND_FOOT_SITES = ("hind_foot_l", "hind_foot_r")
FORE_FOOT_SITES = tuple(f"fore_foot_{i}" for i in range(4))
FOOT_SITES = (*FORE_FOOT_SITES, *HIND_FOOT_SITES)
FOOT_GEOMS = ("fore0_foot", "fore1_foot", "fore2_foot", "fore3_foot", "tarsus_l_foot",
              "tarsus_r_foot")
TORSO_GEOM = "torso_box"
IMU_SITE = "imu"

HOME_KEY = "home"

# Scene (xml/scene.xml): one model serves every task.
FLOOR_GEOM = "floor"
OBSTACLE_BODY = "obstacle"  # mocap: the box to jump over, the platform to jump down from or up on
OBSTACLE_GEOM = "obstacle_box"
# the custom numeric MJX's JAX collision reads: how many of the candidate contacts it keeps
MAX_CONTACTS_NUMERIC = "max_contact_points"
TARGET_BODY = "target"  # mocap, visual only

# a run directory's files (read by analysis and the notebooks without importing the training code)
CONFIG_NAME, METRICS_NAME = "config.json", "metrics.jsonl"

# the CPU twin's episode seeds kept for the reported tables alone: eval.py --first-seed 10000
# --seeds 30 measures on them; aim fits and pick refuse them, and training never draws a start
# from a raw seed (its keys are split from the run's seed)
REPORT_SEEDS = range(10_000, 11_000)
