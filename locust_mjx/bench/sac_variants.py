"""Our SAC's training throughput under one change at a time, side by side in one process.

A variant is ``key=value[,key=value...]`` over the benchmark's SAC settings: ``num_envs``,
``steps_per_epoch``, ``updates_per_step``, ``batch_size``, ``hidden`` (widths joined by ``x``,
e.g. ``hidden=128x128``), and ``precision``, JAX's default matmul precision level while the
epoch is traced (``default``, ``high``, ``highest``, or ``bf16``: JAX's dot algorithm
``BF16_BF16_F32``, bfloat16 inputs with float32 accumulation; parameters, optimiser state and
replay stay float32). JAX documents ``default`` as the fastest the backend offers for float32
(TF32 products on recent NVIDIA GPUs) and ``highest`` as full float32. JAX's own ``bfloat16``
precision name is an alias of ``default``, not bfloat16 products, hence ``bf16`` here.
``max_contacts`` (a number, or ``none``) sets the env's EnvConfig.max_contacts, the candidate
contacts MJX's solver keeps. ``baseline`` is the preset as it is. Each row is the ``sac`` section's
measurement (:func:`sac_rates.sac_section`), and ``speed_vs_first`` compares it with the first
row. A variant that is faster but trains worse is no win: check its learning before adopting it.
"""

from __future__ import annotations

import contextlib
import dataclasses

import jax

from locust_mjx.bench.config import SacBench, parse_cap
from locust_mjx.bench.sac_rates import resolve, sac_section

INT_KEYS = ("num_envs", "steps_per_epoch", "updates_per_step", "batch_size")
# our names -> jax.default_matmul_precision's
PRECISIONS = {"default": "default", "high": "high", "highest": "highest", "bf16": "BF16_BF16_F32"}


def parse_sac_variant(text: str) -> tuple[dict, str | None]:
    """``"batch_size=2048,precision=highest"`` -> ({"batch_size": 2048}, "highest")."""
    overrides, precision = {}, None
    if text == "baseline":
        return overrides, precision
    for part in text.split(","):
        key, sep, value = part.partition("=")
        try:
            if not sep:
                raise ValueError
            if key in INT_KEYS:
                overrides[key] = int(value)
            elif key == "hidden":
                overrides[key] = tuple(int(w) for w in value.split("x"))
            elif key == "precision" and value in PRECISIONS:
                precision = value
            elif key == "max_contacts":
                overrides[key] = parse_cap(value)
            else:
                raise ValueError
        except ValueError:
            raise ValueError(f"sac variant {text!r}: {part!r} is not one of {', '.join(INT_KEYS)}"
                             f"=INT, hidden=WxW..., precision={'/'.join(PRECISIONS)}, "
                             "max_contacts=INT/none") from None
    return overrides, precision


def sac_variants_section(base: SacBench, variants: list[str], repeats: int) -> list[dict]:
    if not variants:
        raise ValueError("--sac-variants is empty: name at least one (e.g. baseline)")
    parsed = [(v, *parse_sac_variant(v)) for v in variants]  # all checked before any runs
    rows = []
    for name, overrides, precision in parsed:
        env = {k: overrides.pop(k) for k in ("max_contacts",) if k in overrides}
        train = resolve(dataclasses.replace(base, **overrides))
        train = dataclasses.replace(train, env=dataclasses.replace(train.env, **env))
        scope = (jax.default_matmul_precision(PRECISIONS[precision]) if precision
                 else contextlib.nullcontext())
        with scope:
            row = {"variant": name, "precision": precision or "default",
                   **sac_section(train, repeats)}
        rows.append(row)
        print(f"  sac {name:<30} {row['env_steps_per_s']:>12,.0f} env steps/s, "
              f"{row['grad_steps_per_s']:>8,.1f} grad steps/s", flush=True)
    for r in rows:
        r["speed_vs_first"] = r["env_steps_per_s"] / rows[0]["env_steps_per_s"]
    return rows
