"""Several training runs side by side in one compiled program: ``python train.py fast --sweep
seed=0,1,2 --sweep sac.ema-decay=0.99,0.999``.

Each ``--sweep`` item is ``setting=value,value,...`` (the variants are every combination of the
items' values) or a JSON file holding a list of ``{setting: value}`` objects (one variant each).
A setting is a dotted field of the training config (``seed``, ``sac.actor_lr``,
``loop.n_step``, ``env.hold_steps``); a value is JSON (``3e-4``, ``true``, ``[512,512]``) or a
plain word. Every variant is a complete run directory of its own (config.json, metrics.jsonl,
policies, checkpoints) under the sweep's directory, beside ``sweep.json`` (what each variant
changed) and, at the end, ``sweep.md`` (their final evaluations side by side).

One jitted call steps every variant's epoch, so the variants share one program and one device:
their shapes may differ (batch sizes, network widths, n-step windows), since each is a separate
computation within the program, and each keeps its own random keys, so that a variant trains
exactly as it would alone. With ``--sweep-vmap`` the variants that differ only in their seed
run as one vmapped computation instead, which matches a variant alone to float rounding.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
import time
import typing
from pathlib import Path

import jax
import jax.numpy as jnp

from locust_mjx.constants import METRICS_NAME
from locust_mjx.core.serialize import from_json, to_json
from locust_mjx.learn.learners import learner, names
from locust_mjx.run.config import TrainConfig
from locust_mjx.run.layout import eval_rows
from locust_mjx.run.ranking import eval_score

SWEEP_NAME = "sweep.json"
TABLE_NAME = "sweep.md"
# settings that belong to the sweep as a whole, not to one variant
SHARED = ("run_dir", "resume", "overwrite", "progress", "devices", "distributed",
          "time_limit_min", "sweep")


def split_values(text: str) -> list[str]:
    """``a,[1,2],b`` -> ``['a', '[1,2]', 'b']``: commas inside brackets belong to a value."""
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += (ch in "[({") - (ch in "])}")
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    return [v.strip() for v in [*out, cur]]


def parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_items(items: tuple[str, ...]) -> list[dict]:
    """The variants (each a ``{setting: value}`` dict) that the ``--sweep`` items describe."""
    grid, listed = [], []
    for item in items:
        if "=" not in item:
            path = Path(item)
            if not path.is_file():
                raise ValueError(f"--sweep {item!r}: neither setting=value,... nor a JSON file")
            try:
                variants = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(f"--sweep {path}: not valid JSON ({err})") from err
            if not (isinstance(variants, list) and variants
                    and all(isinstance(v, dict) for v in variants)):
                raise ValueError(f"--sweep {path}: expected a non-empty JSON list of "
                                 "{setting: value} objects")
            listed.append(variants)
            continue
        name, values = item.split("=", 1)
        if not name.strip() or not values.strip():
            raise ValueError(f"--sweep {item!r}: expected setting=value,value,...")
        grid.append([{name.strip(): parse_value(v)} for v in split_values(values)])
    variants = [{k: v for part in combo for k, v in part.items()}
                for combo in itertools.product(*grid, *listed)]
    if not variants:
        raise ValueError("--sweep: no variants")
    return variants


def apply(cfg: TrainConfig, overrides: dict) -> TrainConfig:
    """``cfg`` with each dotted setting of ``overrides`` set; an unknown setting, one that the
    whole sweep shares, or a value of the wrong kind is named in a ValueError."""
    data = to_json(cfg)
    for dotted, value in overrides.items():
        path = dotted.replace("-", "_").split(".")
        if path[0] in SHARED:
            raise ValueError(f"--sweep {dotted}: the variants of a sweep share it; set it once, "
                             "outside --sweep")
        node = data
        for part in path[:-1]:
            node = node.get(part) if isinstance(node, dict) else None
            if not isinstance(node, dict):
                break
        if not isinstance(node, dict) or path[-1] not in node:
            raise ValueError(f"--sweep {dotted}: no such setting (see python train.py --help)")
        if value is None and _admits_none(path):  # an optional setting turned off
            node[path[-1]] = None
            continue
        node[path[-1]] = _checked(dotted, node[path[-1]], value)
    return from_json(TrainConfig, data)


def _admits_none(path: list[str]) -> bool:
    """Whether the setting at ``path`` (under TrainConfig) is typed as optional (``X | None``)."""
    tp = TrainConfig
    for part in path:
        tp = next((a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)), tp)
        tp = typing.get_type_hints(tp)[part]
    return type(None) in typing.get_args(tp)


def _checked(name: str, old, new):
    number = (int, float)
    if isinstance(old, bool) or isinstance(new, bool):
        ok = isinstance(old, bool) and isinstance(new, bool) or old is None
    elif isinstance(old, number):
        ok = isinstance(new, number) and (isinstance(old, float) or float(new).is_integer())
        new = type(old)(new) if ok else new
    elif isinstance(old, (list, dict, str)):
        ok = isinstance(new, type(old))
    else:
        ok = True  # None: an optional setting, checked by the config itself
    if not ok:
        raise ValueError(f"--sweep {name}={json.dumps(new)}: expected a value like "
                         f"{json.dumps(old)}")
    return new


def variant_name(i: int, overrides: dict) -> str:
    """A directory name: its index, then what it changes (``03-seed=2-sac.actor_lr=0.001``)."""
    text = "-".join(f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in overrides.items())
    return re.sub(r"[^A-Za-z0-9_.=,+-]", "", f"{i:02d}-{text}" if text else f"{i:02d}")[:120]


def joint_epoch(trainers, groups: list[list[int]] | None = None):
    """One jitted, carry-donating call that runs the epoch of each trainer on its own carry:
    ``(carry_1, ..., carry_n) -> ((carry_1, metrics_1), ..., (carry_n, metrics_n))``. Each
    epoch is a separate computation of the one program, with its own keys and shapes, except
    that the trainers of one of ``groups`` (indices of trainers whose epochs are the same
    function: :func:`seed_groups`) run as one vmapped computation over their stacked carries."""
    groups = groups or [[i] for i in range(len(trainers))]

    def epochs(carries):
        out = [None] * len(trainers)
        for group in groups:
            if len(group) == 1:
                out[group[0]] = trainers[group[0]]._epoch(carries[group[0]])
                continue
            stacked = jax.tree.map(lambda *x: jnp.stack(x), *[carries[i] for i in group])
            batched = jax.vmap(trainers[group[0]]._epoch)(stacked)
            for j, i in enumerate(group):
                out[i] = jax.tree.map(lambda x, j=j: x[j], batched)
        return tuple(out)

    return jax.jit(epochs, donate_argnums=0)


def seed_groups(cfgs: list[TrainConfig]) -> list[list[int]]:
    """The variants grouped by their config with the seed and run directory left out: within a
    group every epoch is the same function of its carry (the seed enters only the carry's keys
    and the evaluation's), so a group can run vmapped."""
    groups: dict[str, list[int]] = {}
    for i, cfg in enumerate(cfgs):
        rest = dataclasses.replace(cfg, seed=0, run_dir=None, resume=None)
        groups.setdefault(json.dumps(to_json(rest), sort_keys=True), []).append(i)
    return list(groups.values())


def is_sweep(cfg: TrainConfig) -> bool:
    """A new sweep, or the resume of one (its directory holds ``sweep.json``)."""
    return bool(cfg.sweep) or (cfg.resume is not None and (Path(cfg.resume) / SWEEP_NAME).is_file())


def check_vmap(cfg: TrainConfig) -> None:
    """Refuse ``sweep_vmap`` on a run that is no sweep, where it would do nothing."""
    if cfg.sweep_vmap and not is_sweep(cfg):
        raise ValueError("--sweep-vmap batches the seeds of a sweep: give --sweep seed=0,1,... "
                         "too, or --resume a sweep's directory")


def check_shared(cfg: TrainConfig) -> None:
    if not learner(cfg.algo).sweep:
        raise ValueError(f"--sweep: algo {cfg.algo} trains in a loop of its own; sweep "
                         f"{', '.join(names(sweep=True))}")
    if cfg.env.impl == "warp":
        raise ValueError("--sweep runs every variant in one JAX program on one device: use "
                         "--env.impl jax")
    if (cfg.devices or 1) > 1 or cfg.distributed:
        raise ValueError("--sweep trains on one device: leave out --devices and --distributed")


class Sweep:
    """The runs of a sweep, trained epoch by epoch in one jitted call."""

    def __init__(self, cfg: TrainConfig, preset: str = "custom"):
        from locust_mjx.run.algos import make_run  # noqa: PLC0415  (algos imports the runs)

        check_shared(cfg)
        self.dir, variants = self._prepare(cfg, preset)
        base = dataclasses.replace(cfg, sweep=(), sweep_vmap=False, progress=False, resume=None,
                                   run_dir=None, overwrite=False, devices=1)
        self.runs = []
        for name, overrides in variants.items():
            vcfg = apply(base, overrides)
            check_shared(vcfg)
            where = {"resume": self.dir / name} if cfg.resume is not None else {
                "run_dir": self.dir / name}
            self.runs.append(make_run(dataclasses.replace(vcfg, **where), preset))
        self.names = list(variants)
        self.time_limit_min = cfg.time_limit_min
        self.vmap = cfg.sweep_vmap
        self._epochs = {}

    def _prepare(self, cfg: TrainConfig, preset: str) -> tuple[Path, dict]:
        if cfg.resume is not None:
            path = Path(cfg.resume) / SWEEP_NAME
            if not path.is_file():
                raise FileNotFoundError(f"--resume {cfg.resume}: no {SWEEP_NAME} there (not a "
                                        "sweep's directory; resume a variant without --sweep)")
            return Path(cfg.resume), json.loads(path.read_text())["variants"]
        variants = parse_items(cfg.sweep)
        for overrides in variants:  # every value checked before anything is written
            apply(cfg, overrides)
        root = Path(cfg.run_dir or Path("runs") / f"{preset}-sweep-{time.strftime('%Y%m%d-%H%M%S')}")
        if root.exists() and any(root.iterdir()):
            raise FileExistsError(f"sweep directory {root} exists and is not empty: choose "
                                  "another --run-dir, or --resume it")
        named = {variant_name(i, o): o for i, o in enumerate(variants)}
        root.mkdir(parents=True, exist_ok=True)
        (root / SWEEP_NAME).write_text(json.dumps({"base": to_json(cfg), "variants": named},
                                                  indent=2))
        return root, named

    def epoch_of(self, active: tuple[int, ...]):
        """The joint epoch of the active variants (compiled once per set of them: the set
        changes only where variants end at different epochs)."""
        if active not in self._epochs:
            groups = None
            if self.vmap:
                groups = seed_groups([self.runs[i].cfg for i in active])
            self._epochs[active] = joint_epoch([self.runs[i].trainer for i in active], groups)
        return self._epochs[active]

    def train(self) -> Path:
        print(f"sweep directory: {self.dir} ({len(self.runs)} variants)", flush=True)
        progress = []
        # the time limit counts from here, as a run's own does: opening the runs (their first
        # compiles, a resume's restore) is part of it
        t_start = time.perf_counter()
        try:
            for run in self.runs:
                progress.append(run.open())
            while True:
                active = tuple(i for i, p in enumerate(progress)
                               if p.epoch < p.epochs and not p.stopped)
                if not active:
                    break
                t0 = time.perf_counter()
                out = self.epoch_of(active)(tuple(progress[i].carry for i in active))
                out = jax.device_get(out)  # waits for the epoch, so that dt measures it
                dt = time.perf_counter() - t0
                limit = self.time_limit_min
                stop = limit is not None and time.perf_counter() - t_start > 60 * limit
                for i, (carry, metrics) in zip(active, out, strict=True):
                    progress[i].carry = carry
                    m = self.runs[i].end_epoch(progress[i], {k: float(v) for k, v in metrics.items()},
                                               dt, stop)
                    self._report(i, m)
        finally:
            for run, p in zip(self.runs, progress, strict=False):
                run.close(p)
        self.write_table()
        return self.dir

    def _report(self, i: int, m: dict) -> None:
        if "eval/tasks_at_target" in m:
            print(f"{self.names[i]}: epoch {m['epoch']}, {m['env_steps']} env steps, "
                  f"{m['eval/tasks_at_target']:.0f} tasks at target, landing error "
                  f"{m['eval/landing_error_cm']:.2f} cm", flush=True)

    def write_table(self) -> Path:
        """``sweep.md``: each variant's changes and its best and last in-training evaluation."""
        rows = ["| variant | env steps | best: tasks at target | best: mean error (cm) | "
                "last: tasks at target | last: mean error (cm) |", "|---|---|---|---|---|---|"]
        for name, run in zip(self.names, self.runs, strict=True):
            logged = (run.run_dir / METRICS_NAME).is_file()
            evals = eval_rows(run.run_dir) if logged else []
            if not evals:
                rows.append(f"| {name} | - | - | - | - | - |")
                continue
            best = max(evals, key=eval_score)  # as policy-best/ was chosen
            last = evals[-1]
            rows.append(f"| {name} | {last['env_steps']} | {best['eval/tasks_at_target']:.0f} | "
                        f"{best['eval/landing_error_cm']:.2f} | {last['eval/tasks_at_target']:.0f}"
                        f" | {last['eval/landing_error_cm']:.2f} |")
        path = self.dir / TABLE_NAME
        path.write_text("\n".join(rows) + "\n")
        print("\n".join(rows), flush=True)
        return path
