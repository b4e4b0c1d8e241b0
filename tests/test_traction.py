"""The take-off's friction demand: contact forces of a robot at rest against its weight (CPU
MuJoCo), the row summary by hand, and the command's one-line refusal."""

import subprocess
import sys

import jax
import numpy as np
import pytest

from locust_mjx.env.config import EnvConfig, InitNoise
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import traction
from locust_mjx.robot.model import total_mass


@pytest.fixture(scope="module")
def twin():
    return CpuLocustEnv(EnvConfig(hold_steps=40, noise=InitNoise(0, 0, 0, 0, 0, 0, 0)))


@pytest.mark.parametrize("kind", ("flat", "down"))  # on the floor, and on the platform's top
def test_a_robot_at_rest_presses_its_weight_into_the_ground_and_pulls_at_nothing(twin, kind):
    twin.reset(jax.random.PRNGKey(0), FixedTask(kind, 0.5).to_task())
    for _ in range(30):  # the hold PD keeps the crouch while the start settles
        twin.step(np.zeros(9))
    weight = total_mass(twin.model) * 9.81
    normal, tangential, each = traction.ground_forces(twin.model, twin.data, twin.frame)
    assert normal == pytest.approx(weight, rel=0.03)
    assert tangential < 0.02 * weight
    assert len(each) >= 4 and sum(n for n, _ in each) == pytest.approx(normal, rel=0.01)


def test_the_row_summary_by_hand():
    weight = 1.0
    pushes = traction.Forces(normal=[1.0, 2.0, 0.01], tangential=[0.2, 1.6, 0.01],
                             worst_contact=[0.3, 0.9, 0.0])
    gentle = traction.Forces(normal=[1.0], tangential=[0.1], worst_contact=[0.2])
    s = traction.summarize([pushes, gentle], weight)
    # the grazing third substep (under 5% of the weight) counts for nothing
    assert s["net_peak"] == pytest.approx((0.8 + 0.1) / 2) and s["net_peak_max"] == pytest.approx(0.8)
    assert s["contact_peak"] == pytest.approx((0.9 + 0.2) / 2)
    assert s["share_above"] == pytest.approx((2.0 / 3.0 + 0.0) / 2)


def test_the_command_refuses_a_missing_policy(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.traction",
                           str(tmp_path / "nope")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "nope" in proc.stderr


ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
TABLES = ("results/gpu_fast_landing_h100/traction.md", "results/gpu_hold20_300m/traction.md",
          "results/gpu_fast_nominal_h100/seed0/traction.md", "results/gpu_fast_c51_h100/traction.md",
          "results/gpu_fast_c51_s1_h200/traction.md")


def test_docs_show_the_landing_policys_table_and_name_the_others():
    docs = (ROOT / "docs" / "robustness.md").read_text()
    assert (ROOT / TABLES[0]).read_text().strip() in docs
    for table in TABLES[1:]:
        assert table in docs and (ROOT / table).read_text().startswith("| type | distance |")


@pytest.mark.timeout(600)
def test_a_row_of_the_table_replays_and_stays_inside_the_friction_cone():
    from locust_mjx.evaluate.evaluation import env_config_of
    from locust_mjx.learn.policy import Policy

    policy = Policy(ROOT / "results" / "gpu_fast_landing_h100" / "policy")
    twin = CpuLocustEnv(env_config_of(policy))
    weight = total_mass(twin.model) * 9.81
    task = FixedTask("over", 0.5)
    got = traction.summarize([traction.takeoff_forces(twin, policy, task, s, weight)
                              for s in range(10000, 10010)], weight)
    (line,) = [row for row in (ROOT / TABLES[0]).read_text().splitlines()
               if row.startswith("| over | 50 cm |")]
    net, net_max = (float(v) for v in line.split("|")[4].split(";"))
    share = float(line.split("|")[6].strip().rstrip("%"))
    # the contacts amplify tiny differences between builds: a tolerance, not the last digit
    assert got["net_peak"] == pytest.approx(net, abs=0.02)
    assert got["net_peak_max"] == pytest.approx(net_max, abs=0.02)
    assert 100 * got["share_above"] == pytest.approx(share, abs=3)
    friction = float(twin.model.geom_friction[twin.frame.floor_geom, 0])
    assert got["contact_peak"] <= friction + 0.01  # Coulomb: no contact pulls past its cone
