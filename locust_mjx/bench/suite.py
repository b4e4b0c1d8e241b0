"""Runs the selected sections in one process and assembles the result."""

from __future__ import annotations

import dataclasses

import jax
import mujoco

from locust_mjx.bench import report
from locust_mjx.bench.common import cpu_name, peak_bytes_in_use, usable_cores
from locust_mjx.bench.config import BenchConfig
from locust_mjx.env.config import EnvConfig


def machine() -> dict:
    device = jax.devices()[0]
    return {"device": f"{device.platform}: {device.device_kind}", "device_count": jax.device_count(),
            "cpu": cpu_name(), "cores": usable_cores(), "jax": jax.__version__,
            "mujoco": mujoco.__version__}


def run_sections(cfg: BenchConfig, result: dict) -> dict:
    # imported here so that `--help` and a run of one section stay quick
    from locust_mjx.bench.backend import backend_section  # noqa: PLC0415
    from locust_mjx.bench.backend_train import backend_train_section  # noqa: PLC0415
    from locust_mjx.bench.contacts import contacts_section  # noqa: PLC0415
    from locust_mjx.bench.cpu_rates import cpu_section  # noqa: PLC0415
    from locust_mjx.bench.env_rates import mjx_section, randomisation_section  # noqa: PLC0415
    from locust_mjx.bench.host_train import core_counts, host_train_section  # noqa: PLC0415
    from locust_mjx.bench.memory import memory_section  # noqa: PLC0415
    from locust_mjx.bench.peers import brax_sac_section, sb3_sac_section  # noqa: PLC0415
    from locust_mjx.bench.sac_rates import resolve, sac_section  # noqa: PLC0415
    from locust_mjx.bench.sac_variants import sac_variants_section  # noqa: PLC0415
    from locust_mjx.bench.solver import solver_section  # noqa: PLC0415
    from locust_mjx.bench.xla_flags import xla_flags_section  # noqa: PLC0415
    from locust_mjx.env.locust_env import LocustEnv  # noqa: PLC0415

    train = resolve(cfg.sac)
    threads = cfg.threads or usable_cores()
    # memory first: its measured replay buffer is freed before the training sections allocate
    steps = {
        "memory": lambda: memory_section(train),
        "mjx": lambda: mjx_section(LocustEnv(EnvConfig()), cfg.envs, cfg.steps, cfg.repeats),
        "cpu": lambda: cpu_section(threads, cfg.rollouts_per_thread, cfg.rollout_steps, cfg.repeats,
                                   cfg.cpu_seconds),
        "sac": lambda: sac_section(train, cfg.sac.repeats),
        "brax": lambda: brax_sac_section(train, cfg.sac.repeats, cfg.sac.brax_eval_envs),
        "sb3": lambda: sb3_sac_section(cfg.sb3),
        "solver": lambda: solver_section(cfg.solver_variants, cfg.solver_envs, cfg.steps,
                                         cfg.repeats),
        "sac_variants": lambda: sac_variants_section(cfg.sac, cfg.sac_variants, cfg.sac.repeats),
        "xla_flags": lambda: xla_flags_section(cfg.sac, cfg.compiler_flag_variants, cfg.compile_cache),
        "backend": lambda: backend_section(cfg.backend_impls, cfg.backend_envs, cfg.backend_steps,
                                           cfg.repeats),
        "backend_train": lambda: backend_train_section(train, cfg.backend_impls, cfg.steps,
                                                       cfg.repeats, cfg.sac.repeats),
        "host_train": lambda: host_train_section(
            dataclasses.replace(cfg.sac, preset=cfg.host_preset), cfg.host_impls,
            core_counts(cfg.host_cores, threads), cfg.host_collect_seconds, cfg.compile_cache),
        "randomisation": lambda: randomisation_section(cfg.envs, cfg.steps, cfg.repeats),
        "contacts": lambda: contacts_section(cfg.contact_caps, cfg.contact_envs, cfg.steps,
                                             cfg.repeats, cfg.contact_touch_steps),
    }
    names = {"brax": "brax_sac", "sb3": "sb3_sac"}
    for section in ("memory", "mjx", "cpu", "sac", "brax", "sb3", "solver", "sac_variants",
                    "xla_flags", "backend", "backend_train", "host_train", "randomisation",
                    "contacts"):
        if section in cfg.selected():
            print(f"[bench] {section} ...", flush=True)
            # JAX's in-memory trace caches make a program's HLO depend on what this process
            # traced before (a helper traced earlier is lowered as one more private function),
            # and with it the persistent-cache key: cleared, each section lowers its programs as
            # a fresh process would, so it loads what another section or run already compiled
            jax.clear_caches()
            result[names.get(section, section)] = steps[section]()
            if cfg.json:  # a run cut short by a time limit still leaves the sections it finished
                report.write_json(result, cfg.json)
    return result


def main(cfg: BenchConfig) -> dict:
    if not cfg.compile_cache:
        jax.config.update("jax_enable_compilation_cache", False)
    result = {"machine": machine(), "config": dataclasses.asdict(cfg)}
    run_sections(cfg, result)
    if "memory" in result and result.get("mjx"):
        result["memory"]["state_bytes_per_env_measured"] = result["mjx"][-1]["state_bytes_per_env_measured"]
    if "memory" in result:
        result["memory"]["peak_bytes_in_use"] = peak_bytes_in_use()
    result["compile"] = report.compile_summary(result)
    result["ratios"] = report.ratios(result)
    report.print_report(result)
    if cfg.json:
        report.write_json(result, cfg.json)
    return result
