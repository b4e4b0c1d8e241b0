"""EnvConfig.max_contacts, the candidate contacts MJX's solver keeps: its config (checked, read
as None from a run written before it, reaching MJX only), and how many contacts touch at once in
CPU MuJoCo, what it must hold: the count of a robot at rest by hand, the summary by hand, the
command on the shipped policy at one start, and its one-line refusals. (MJX with the cap against
MJX without: tests/test_mjx_physics.py.)"""

import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from mujoco import mjx

from locust_mjx.env.config import EnvConfig, InitNoise
from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import contact_count
from locust_mjx.run.config import PRESETS, saved_config, to_json

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "results" / "gpu_fast_c51_s1_h200" / "policy"


def test_the_cap_reaches_mjx_and_only_mjx():
    def contacts(cfg):
        env = LocustEnv(cfg)
        return mjx.make_data(env.mjx_model)._impl.ncon, env.mj_model.nnumeric  # noqa: SLF001

    assert contacts(EnvConfig()) == (24, 1) and contacts(EnvConfig(max_contacts=None)) == (112, 0)
    assert contacts(EnvConfig(max_contacts=5)) == (5, 1)
    assert CpuLocustEnv(EnvConfig()).model.nnumeric == 0  # the CPU twin solves what touches
    assert all(cfg.env.max_contacts == 24 for _, cfg in PRESETS.values())


@pytest.mark.parametrize("bad", (0, -3, 2.5, True, "24"))
def test_a_bad_cap_is_named(bad):
    with pytest.raises(ValueError, match="EnvConfig.max_contacts"):
        EnvConfig(max_contacts=bad)


def test_a_run_written_before_the_cap_reads_as_every_contact():
    data = json.loads(json.dumps(to_json(PRESETS["fast"][1])))
    assert saved_config(data).env.max_contacts == 24
    del data["env"]["max_contacts"]
    assert saved_config(data).env.max_contacts is None
    old = json.loads((ROOT / "results" / "gpu_fast_c51_s3_h100" / "config.json").read_text())
    assert "max_contacts" not in old["env"] and saved_config(old).env.max_contacts is None


def test_a_robot_at_rest_touches_with_its_six_feet():
    """Held in its crouch on the floor, the robot stands on its 6 foot spheres and nothing
    else (docs/robot.md: every link clears the floor in the home stance)."""
    twin = CpuLocustEnv(EnvConfig(hold_steps=40, noise=InitNoise(0, 0, 0, 0, 0, 0, 0)))
    counts = []
    twin.on_substep = lambda d: counts.append(d.ncon)
    twin.reset(jax.random.PRNGKey(0), FixedTask("flat", 0.5).to_task())
    for _ in range(30):
        twin.step(np.zeros(9))
    assert len(counts) == 30 * twin.n_substeps and counts[-1] == 6


def test_the_summary_by_hand():
    s = contact_count.summarize([np.array([0, 6, 6, 9]), np.array([2, 30])], cap=8)
    assert (s["episodes"], s["substeps"], s["max"], s["above_cap"]) == (2, 6, 30, 2)
    assert s["histogram"][6] == 2 and sum(s["histogram"]) == 6 and len(s["histogram"]) == 31


def run(*args):
    return subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.contact_count", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_the_command_counts_the_shipped_policys_jump(tmp_path):
    out = tmp_path / "c.json"
    proc = run(SHIPPED, "--types", "over", "--distances", "0.5", "--seeds", "1", "--json", out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    row = json.loads(out.read_text())["rows"][0]
    assert (row["type"], row["distance"], row["episodes"]) == ("over", 0.5, 1)
    assert row["substeps"] == sum(row["histogram"]) and row["substeps"] % 10 == 0
    assert 6 <= row["max"] < EnvConfig().max_contacts  # it stands on its feet, under the cap
    assert f"| over | 50 cm | 1 | {row['substeps']} | {row['max']} |" in proc.stdout
    again = run(SHIPPED, "--types", "over", "--distances", "0.5", "--seeds", "1", "--json", out)
    assert again.returncode == 2 and "exists" in again.stderr and "Traceback" not in again.stderr


def test_a_walking_policy_is_refused_in_one_line():
    proc = run(ROOT / "results" / "cpu_walk_109m" / "policy-best", "--seeds", "1")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "trained on the 'walk' task" in proc.stderr


def test_the_reporting_seeds_are_refused_in_one_line():
    proc = run(SHIPPED, "--first-seed", "10000", "--seeds", "2")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "reporting seeds" in proc.stderr


def test_the_docs_show_the_counts_and_the_benchmark():
    """docs/robot.md's table is the count's json; docs/performance.md's rows and ratio are the
    benchmark's json."""
    counted = json.loads((ROOT / "docs" / "contact_count.json").read_text())
    assert contact_count.table_markdown(counted["rows"], counted["cap"]) in (
        ROOT / "docs" / "robot.md").read_text()
    assert counted["cap"] == EnvConfig().max_contacts
    assert max(r["max"] for r in counted["rows"]) < counted["cap"]
    perf = (ROOT / "docs" / "performance.md").read_text()
    bench = json.loads((ROOT / "docs" / "bench" / "cpu_contacts.json").read_text())
    touching = bench["contacts"]["touching"]
    assert (f"at most {touching['max']} contacts touch at once: "
            f"{100 * touching['share_above']['8']:.3f}% of the env steps have more than 8,\n"
            f"{100 * touching['share_above']['16']:.3f}% more than 16, none more than 24") in perf
    assert touching["share_above"]["24"] == 0 and touching["max"] <= 24
    assert f"flailing, at {touching['max']} (" in (ROOT / "docs" / "robot.md").read_text()
    for r in bench["contacts"]["caps"]:
        assert (f"| {r['max_contacts']} | {r['contacts']} | {r['constraint_rows']} | "
                f"{r['env_steps_per_s']:,.0f} | {r['speed_vs_first']:.2f} | "
                f"{r['distance_vs_first_cm']:+.3f} cm |") in perf
    assert f"falls from 94,884 B to {bench['memory']['env_state_bytes_per_env']:,} B" in perf
    capped, uncapped = json.loads(
        (ROOT / "docs" / "bench" / "cpu_contacts_train.json").read_text())["sac_variants"]
    assert (capped["variant"], uncapped["variant"]) == ("baseline", "max_contacts=none")
    assert (f"{capped['env_steps_per_s']:.0f} training env\nsteps/s with the cap against "
            f"{uncapped['env_steps_per_s']:.0f} without, "
            f"{capped['env_steps_per_s'] / uncapped['env_steps_per_s']:.2f} x") in perf
