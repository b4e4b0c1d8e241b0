"""Throughput of a sweep of seeds, stepped one after another in its program (``train.py
--sweep seed=...``) against vmapped (``--sweep-vmap``), side by side in one process:

    python tools/sweep_vmap_bench.py --preset fast --seeds 3

Every seed is the preset's trainer on its own carry (nominal physics, as the benchmark's ``sac``
section). Three programs are compiled ahead of time and timed on the same carries: one seed
alone, the seeds one after another, and the seeds vmapped; each prints its env steps/s per
seed and in all, the best of ``--repeats`` epochs after an untimed first one, and the ratios
to the sequential sweep and to one seed alone.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from locust_mjx.core.runtime import configure_cpu_runtime

configure_cpu_runtime()

import jax  # noqa: E402

from locust_mjx.bench.common import aot_compile, best_seconds  # noqa: E402
from locust_mjx.bench.config import SacBench  # noqa: E402
from locust_mjx.bench.sac_rates import make_trainer, resolve  # noqa: E402
from locust_mjx.run.sweep import joint_epoch  # noqa: E402


def timed(epoch, carries: tuple, repeats: int) -> tuple[float, float, tuple]:
    """Compile ``epoch`` on ``carries``, run it once untimed, then the best of ``repeats``
    epochs: (compile s, epoch s, the carries after)."""
    compiled, compile_s = aot_compile(epoch, carries)
    holder = {"carries": tuple(c for c, _ in compiled(carries))}
    jax.block_until_ready(holder["carries"])

    def call():
        out = compiled(holder["carries"])
        holder["carries"] = tuple(c for c, _ in out)
        return [m for _, m in out]

    return compile_s, best_seconds(call, repeats), holder["carries"]


def main() -> None:
    top = argparse.ArgumentParser(description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    top.add_argument("--preset", default="fast", help="a train.py preset (default: fast)")
    top.add_argument("--seeds", type=int, default=3, help="variants of the sweep (default: 3)")
    top.add_argument("--num-envs", type=int, help="the preset's envs per seed (default: its own)")
    top.add_argument("--replay-capacity", type=int, help="per seed (default: the preset's)")
    top.add_argument("--repeats", type=int, default=2, help="timed epochs (default: 2)")
    top.add_argument("--json", type=Path, help="write the rows here too")
    args = top.parse_args()
    if args.seeds < 2:
        top.error(f"--seeds {args.seeds}: a sweep needs at least 2")
    train = resolve(SacBench(preset=args.preset, num_envs=args.num_envs,
                             replay_capacity=args.replay_capacity))
    trainer, loop = make_trainer(train), train.loop
    keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
    carries = tuple(trainer.prefill(trainer.init(k)) for k in keys)
    per_epoch = loop.num_envs * loop.steps_per_epoch
    n = args.seeds
    rows = []
    for name, seeds, groups in (("one seed alone", 1, None), ("sequential", n, None),
                                ("vmapped", n, [list(range(n))])):
        epoch = joint_epoch([trainer] * seeds, groups)
        compile_s, epoch_s, after = timed(epoch, carries[:seeds], args.repeats)
        carries = after + carries[seeds:]
        rows.append({"program": name, "seeds": seeds, "num_envs": loop.num_envs,
                     "epoch_s": epoch_s, "compile_s": compile_s,
                     "env_steps_per_s_per_seed": per_epoch / epoch_s,
                     "env_steps_per_s": seeds * per_epoch / epoch_s})
        # a row as soon as it is timed, so a run cut short still reports what it measured
        print(f"{name}: {epoch_s:.3f} s an epoch, compiled in {compile_s:.1f} s, "
              f"{rows[-1]['env_steps_per_s']:,.0f} env steps/s in all", flush=True)
    for r in rows:
        r["per_seed_vs_alone"] = r["env_steps_per_s_per_seed"] / rows[0]["env_steps_per_s_per_seed"]
        r["vs_sequential"] = r["env_steps_per_s"] / rows[1]["env_steps_per_s"]
    device = jax.devices()[0]
    print(f"{args.preset} preset, {loop.num_envs} envs a seed, on {device.device_kind}")
    print("| program | seeds | epoch (s) | compile (s) | env steps/s a seed | in all "
          "| a seed vs alone | in all vs sequential |\n|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['program']} | {r['seeds']} | {r['epoch_s']:.3f} | {r['compile_s']:.1f} "
              f"| {r['env_steps_per_s_per_seed']:,.0f} | {r['env_steps_per_s']:,.0f} "
              f"| {r['per_seed_vs_alone']:.2f} | {r['vs_sequential']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps({"preset": args.preset, "device": device.device_kind,
                                         "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
