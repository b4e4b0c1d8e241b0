"""The benchmark end to end at a tiny size on the CPU: every section runs through the command line
and lands in the JSON with positive, finite numbers (SB3 is skipped where torch is absent).

brax's SAC is left out here: it compiles four MJX programs of its own (over ten minutes on the
2-core CI machine); it runs in the full benchmark on the GPU (docs/performance.md). Our SAC runs
at the smoke preset's exact shapes, so its compiled epoch is the one CI's smoke run loads from the
persistent compilation cache.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx.env.features import OBS_SIZE
from locust_mjx.env.scene import load_model

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--sections", "mjx", "cpu", "sac", "sb3", "memory", "solver", "sac_variants", "xla_flags",
        "backend", "backend_train", "randomisation", "contacts", "--backend-envs", "4",
        "--backend-steps", "5", "--contact-caps", "24", "4", "--contact-envs", "8",
        "--contact-touch-steps", "2",
        "--envs", "8", "--steps", "2", "--repeats", "1", "--cpu-seconds", "0.3",
        "--rollout-steps", "2", "--rollouts-per-thread", "1", "--threads", "2",
        "--sac.preset", "smoke", "--sac.repeats", "1", "--sb3.steps", "20", "--sb3.learning-starts", "10",
        "--sb3.warmup-steps", "2", "--sb3.hidden", "16", "16", "--sb3.device", "cpu",
        "--solver-variants", "baseline", "iterations=1,solver=cg", "--solver-envs", "8",
        # the smoke preset's own widths: the same compiled epoch as the sac section's
        "--sac-variants", "baseline", "hidden=32x32",
        # baseline (a child that loads the sac section's epoch from the compilation cache), and
        # a flag XLA refuses: that child fails at once, which shows the flag reached it
        "--compiler-flag-variants", "baseline", "no_such_xla_flag=1",
        # compile times are not what this test checks; the cache keeps CI reruns short
        "--compile-cache"]


def positive(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.bench", *TINY, "--json", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stdout


@pytest.mark.timeout(900)
def test_every_section_has_positive_rates(bench):
    result, stdout = bench
    row = result["mjx"][0]
    assert row["envs"] == 8
    for key in ("env_steps_per_s", "physics_steps_per_s", "reset_compile_s", "step_compile_s"):
        assert positive(row[key]), key
    for part in ("rollout_one_thread", "rollout_all_cores", "twin"):
        assert positive(result["cpu"][part]["physics_steps_per_s"]), part
    assert result["cpu"]["rollout_all_cores"]["threads"] == 2
    assert positive(result["sac"]["env_steps_per_s"]) and positive(result["sac"]["grad_steps_per_s"])
    assert result["sac"]["num_envs"] == 8 and "brax_sac" not in result
    sb3 = result["sb3_sac"]
    assert ("skipped" in sb3 and "skipped" in stdout) or positive(sb3["env_steps_per_s"])
    for key in ("reset_s", "step_s", "sac_epoch_s", "sac_init_s", "sac_prefill_s"):
        assert positive(result["compile"][key]), key
    for key in ("env_state_bytes_per_env", "transition_bytes", "sac_state_bytes", "training_state_bytes"):
        assert positive(result["memory"][key]), key
    for key in ("mjx_vs_cpu_all_cores", "mjx_vs_cpu_one_thread", "mjx_env_vs_cpu_twin"):
        assert positive(result["ratios"][key]), key


@pytest.mark.timeout(900)
def test_a_transition_is_its_arrays(bench):
    result, _ = bench
    obs, act = OBS_SIZE, load_model().nu
    assert result["memory"]["transition_bytes"] == 4 * (2 * obs + act + 3)
    assert result["machine"]["device"].startswith("cpu")


@pytest.mark.timeout(900)
def test_solver_variants_are_timed_and_checked(bench):
    base, other = bench[0]["solver"]
    assert (base["variant"], other["variant"]) == ("baseline", "iterations=1,solver=cg")
    assert base["speed_vs_first"] == 1.0 and positive(other["speed_vs_first"])
    assert base["distance_change_cm"] == 0.0 and base["apex_change_cm"] == 0.0  # its own reference
    assert 0.1 < base["jump_distance_m"] < 1.0  # the scripted jump of docs/robot.md
    for row in (base, other):
        assert positive(row["env_steps_per_s"]) and math.isfinite(row["distance_change_cm"])
        assert positive(row["max_loop_residual_mm"])
    assert base["max_loop_residual_mm"] < 1.0  # the shipped settings keep the linkage closed
    # one CG iteration does not: the check exists to catch settings that are fast and wrong
    assert other["max_loop_residual_mm"] > 10 * base["max_loop_residual_mm"]


@pytest.mark.timeout(900)
def test_backends_are_timed_and_checked_against_cpu_mujoco(bench):
    result, stdout = bench
    jax_row, warp_row = result["backend"]
    assert (jax_row["impl"], warp_row["impl"]) == ("jax", "warp")
    assert jax_row["envs"] == 4 and jax_row["physics_steps"] == 5
    assert positive(jax_row["physics_steps_per_s"]) and jax_row["speed_vs_first"] == 1.0
    # MJX (float32, open loop on the recorded controls) against CPU MuJoCo (float64, closed loop):
    # the scripted jump of about 90 cm lands within a centimetre, the linkage stays closed
    if "failed" in warp_row:  # no warp-lang here: the row says so, nothing raises
        assert "warp" in warp_row["failed"].lower() and warp_row["speed_vs_first"] is None
        assert "backend warp   failed" in stdout
        rows = [jax_row]
    else:
        assert positive(warp_row["speed_vs_first"])
        rows = [jax_row, warp_row]
    for row in rows:
        assert abs(row["distance_change_cm"]) < 1.0 and abs(row["apex_change_cm"]) < 1.0
        assert abs(row["height_change_cm"]) < 1.0
        assert 0 < row["max_loop_residual_mm"] < 1.0


@pytest.mark.timeout(900)
def test_backend_train_times_the_env_and_training_per_impl(bench):
    result, stdout = bench
    jax_row, warp_row = result["backend_train"]
    assert jax_row["impl"] == "jax" and jax_row["envs"] == 8  # the smoke preset's envs
    for key in ("env_steps_per_s", "physics_steps_per_s", "train_env_steps_per_s",
                "grad_steps_per_s", "epoch_s", "step_compile_s", "epoch_compile_s"):
        assert positive(jax_row[key]), key
    assert jax_row["env_speed_vs_first"] == 1.0 and jax_row["train_speed_vs_first"] == 1.0
    # the same programs as the sac section's (whose preset this is), loaded from the cache
    assert jax_row["train_compile_cache_hits"] == 3
    if "failed" in warp_row:  # no warp-lang here: the env names what it needs
        assert "needs warp-lang" in warp_row["failed"] and warp_row["train_speed_vs_first"] is None
        assert "backend_train warp   failed" in stdout
    else:
        assert positive(warp_row["env_speed_vs_first"]) and positive(warp_row["train_speed_vs_first"])


def test_randomisation_is_timed_beside_the_model_as_compiled(bench):
    result, stdout = bench
    (row,) = result["randomisation"]
    assert row["envs"] == 8
    assert positive(row["fixed_env_steps_per_s"]) and positive(row["randomised_env_steps_per_s"])
    assert row["randomised_vs_fixed"] == row["randomised_env_steps_per_s"] / row["fixed_env_steps_per_s"]
    assert "randomised physics, envs" in stdout


def test_contact_caps_are_timed_and_checked(bench):
    """The default cap against one below the 6 feet the robot stands on: fewer solver rows,
    and the scripted jump replayed in MJX moves, where the default's is MJX's usual one."""
    result, stdout = bench
    kept, starved = result["contacts"]["caps"]
    assert (kept["max_contacts"], kept["contacts"], kept["constraint_rows"]) == (24, 24, 119)
    assert (starved["max_contacts"], starved["contacts"]) == (4, 4)
    assert starved["constraint_rows"] == kept["constraint_rows"] - 4 * 20
    assert kept["speed_vs_first"] == 1.0 and positive(starved["speed_vs_first"])
    assert kept["envs"] == 8 and positive(kept["env_steps_per_s"])
    assert kept["distance_vs_first_cm"] == 0.0 and abs(kept["distance_change_cm"]) < 1.0
    moved = max(abs(starved[f"{k}_vs_first_cm"]) for k in ("distance", "height", "apex"))
    assert moved > 0.1, starved
    assert "contacts 24" in stdout and "max contacts" in stdout
    touching = result["contacts"]["touching"]  # 8 envs x 2 steps of random actions
    assert (touching["envs"], touching["control_steps"]) == (8, 2)
    assert sum(touching["histogram"]) == 16 and len(touching["histogram"]) == touching["max"] + 1
    assert set(touching["share_above"]) == {"24", "4"}
    assert touching["share_above"]["4"] >= touching["share_above"]["24"]


def test_contact_caps_name_a_mistake():
    from locust_mjx.bench.config import BenchConfig, parse_cap

    assert [parse_cap(c) for c in ("none", "None", "24")] == [None, None, 24]
    for bad in (["0"], ["x"], []):
        with pytest.raises(ValueError, match="contact_caps"):
            BenchConfig(contact_caps=bad)
    with pytest.raises(ValueError, match="contact_touch_steps = 0"):
        BenchConfig(contact_touch_steps=0)


def test_backend_names_an_unknown_impl():
    from locust_mjx.bench.config import BenchConfig

    with pytest.raises(ValueError, match=r"\['cuda'\] given; each must be one of jax, warp"):
        BenchConfig(backend_impls=["jax", "cuda"])


def test_solver_variants_parse_and_name_mistakes():
    import mujoco

    from locust_mjx.bench.solver import parse_variant

    assert parse_variant("baseline") == {}
    assert parse_variant("iterations=2,solver=cg,timestep=0.002") == {
        "iterations": 2, "solver": int(mujoco.mjtSolver.mjSOL_CG), "timestep": 0.002}
    with pytest.raises(ValueError, match="'iteration=2' is not OPTION=VALUE"):
        parse_variant("iteration=2")
    with pytest.raises(ValueError, match="'fast' is not a mjtSolver"):
        parse_variant("solver=fast")


@pytest.mark.timeout(900)
def test_merged_sections_give_the_ratios_of_one_run(bench):
    from locust_mjx.bench.merge import merge

    result, _ = bench
    parts = [{"machine": result["machine"], "config": {}, **{k: result[k] for k in keys}}
             for keys in (("mjx", "sac"), ("cpu", "sb3_sac", "memory", "solver"))]
    merged = merge(parts)
    assert merged["ratios"] == result["ratios"] and merged["compile"] == result["compile"]
    assert merged["sac"] == result["sac"] and merged["cpu"] == result["cpu"]
    elsewhere = {**parts[1], "machine": {**result["machine"], "device": "gpu: another card"}}
    with pytest.raises(ValueError, match="ran on another machine"):
        merge([parts[0], elsewhere])
    with pytest.raises(ValueError, match="section 'mjx' is in more than one file"):
        merge([parts[0], parts[0]])


def test_merge_names_a_missing_file_and_keeps_an_existing_output(tmp_path):
    from locust_mjx.bench.merge import MergeArgs, main

    with pytest.raises(FileNotFoundError, match="nope.json"):
        main(MergeArgs(files=(tmp_path / "nope.json",)))
    out = tmp_path / "out.json"
    out.write_text("{}")
    src = ROOT / "docs" / "bench" / "gpu_h100_sac_gpu.json"
    with pytest.raises(FileExistsError, match="--overwrite"):
        main(MergeArgs(files=(src,), json=out))
    assert out.read_text() == "{}"


@pytest.mark.timeout(900)
def test_sac_variants_are_timed_side_by_side(bench):
    base, same = bench[0]["sac_variants"]
    assert (base["variant"], same["variant"]) == ("baseline", "hidden=32x32")
    assert base["speed_vs_first"] == 1.0 and positive(same["speed_vs_first"])
    assert base["hidden"] == same["hidden"] == [32, 32] and base["num_envs"] == 8
    assert positive(same["env_steps_per_s"]) and positive(same["grad_steps_per_s"])
    assert "SAC variant" in bench[1]


@pytest.mark.timeout(900)
def test_xla_flag_variants_run_in_their_own_process(bench):
    base, unknown = bench[0]["xla_flags"]
    assert base["speed_vs_first"] == 1.0 and base["flags"] == ""
    assert positive(base["env_steps_per_s"]) and base["num_envs"] == 8
    # the child loaded all three programs the parent's sac section compiled: the parent's
    # command line must not hold an argument JAX takes into the cache key (one starting with --xla)
    assert base["compile_cache_hits"] == 3
    # the child inherits the parent's flags (this one only the test suite sets, tests/conftest.py) ...
    assert "--xla_backend_optimization_level=0" in base["xla_flags_seen"]
    # ... and gets the variant's: XLA aborted on this one, and the row names it
    assert unknown["flags"] == "--no_such_xla_flag=1"
    assert "no_such_xla_flag" in unknown["failed"] and "speed_vs_first" not in unknown
    assert "SAC under XLA flags" in bench[1]


def test_no_command_line_option_starts_with_xla():
    """JAX hashes every argument of sys.argv that starts with ``--xla`` into its compilation-cache
    key, so an option of ours named so would keep other processes (children, later runs) from
    loading what that command compiled."""
    import dataclasses
    import typing

    from locust_mjx.bench import BenchConfig
    from locust_mjx.evaluate.cli import EvalConfig
    from locust_mjx.run.config import TrainConfig
    from locust_mjx.run.pick import PickConfig

    def names(cls, prefix=""):
        hints = typing.get_type_hints(cls)  # the field types, not the strings of annotations
        for f in dataclasses.fields(cls):
            yield prefix + f.name
            if dataclasses.is_dataclass(hints[f.name]):
                yield from names(hints[f.name], f"{prefix}{f.name}.")

    flat = [n for cls in (BenchConfig, EvalConfig, PickConfig, TrainConfig) for n in names(cls)]
    assert "sac.preset" in flat and "compiler_flag_variants" in flat  # the walk reaches nesting
    assert not [n for n in flat if n.split(".")[0].startswith("xla")]
    assert not [a for a in TINY if a.startswith("--xla")]


def test_xla_flag_variants_name_mistakes():
    from locust_mjx.bench.xla_flags import variant_flags

    assert variant_flags("baseline") == ""
    assert variant_flags("a=1,b=true") == "--a=1 --b=true"
    for bad in ("--a=1", "a=1,,b=2", "a=1 b=2"):
        with pytest.raises(ValueError, match="without dashes"):
            variant_flags(bad)


def test_sac_variants_parse_and_name_mistakes():
    from locust_mjx.bench.sac_variants import parse_sac_variant

    assert parse_sac_variant("baseline") == ({}, None)
    assert parse_sac_variant("hidden=128x64,batch_size=2048,precision=highest") == (
        {"hidden": (128, 64), "batch_size": 2048}, "highest")
    assert parse_sac_variant("precision=bf16") == ({}, "bf16")
    assert parse_sac_variant("max_contacts=none,batch_size=64") == (
        {"max_contacts": None, "batch_size": 64}, None)
    for bad in ("batch=2048", "batch_size=big", "precision=int8", "precision=bfloat16", "hidden",
                "max_contacts=0"):
        with pytest.raises(ValueError, match="is not one of num_envs"):
            parse_sac_variant(bad)
    # an override reaches the trainer's settings (the bench run above only repeats the preset)
    import dataclasses

    from locust_mjx.bench.config import SacBench
    from locust_mjx.bench.sac_rates import resolve

    changed = resolve(dataclasses.replace(SacBench(preset="smoke"), batch_size=16, hidden=(8, 8),
                                          num_envs=4))
    assert (changed.sac.batch_size, changed.actor_hidden, changed.critic_hidden) == (16, (8, 8), (8, 8))
    assert changed.loop.num_envs == 4
