"""Loading and plotting what runs and evaluations wrote; the notebooks call only this."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from locust_mjx.constants import METRICS_NAME
from locust_mjx.evaluate.metrics import SUCCESS_ERROR, at_target


def load_metrics(run_dir) -> dict[str, np.ndarray]:
    """A run's metrics.jsonl as arrays (NaN where an epoch lacks a key, e.g. eval/*)."""
    rows = [json.loads(line) for line in (Path(run_dir) / METRICS_NAME).read_text().splitlines()]
    keys = sorted({k for r in rows for k in r})
    return {k: np.array([r.get(k, np.nan) for r in rows], dtype=float) for k in keys}


def plot_learning_curves(runs: dict[str, str | Path], keys=("episode/return", "episode/distance"),
                         x: str = "env_steps"):
    """One panel per metric, one line per run (label -> run directory); a run that did not log a
    metric (a smoke run's evaluations, say) has no line in its panel."""
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 3.5), squeeze=False)
    for label, run_dir in runs.items():
        m = load_metrics(run_dir)
        for ax, key in zip(axes[0], keys, strict=True):
            if key not in m:
                continue
            ok = np.isfinite(m[key])
            ax.plot(m[x][ok], m[key][ok], label=label)
            ax.set(xlabel=x, ylabel=key)
    axes[0, 0].legend()
    fig.tight_layout()
    return fig


def plot_curves(curves: dict[str, str | Path]):
    """Several runs' time-to-target curves (label -> the ``curve.json`` of ``python -m
    locust_mjx.run.curve``, each snapshot replayed in CPU MuJoCo): the grid's mean landing error
    and its rows at the target against wall clock and against env steps, one line per run."""
    return plot_curve_points({label: json.loads(Path(path).read_text())["points"]
                              for label, path in curves.items()})


def plot_curve_points(named: dict[str, list[dict]], n_rows: int | None = None):
    """The figure of :func:`plot_curves` from the curves' points (label -> points; a single
    unlabelled curve has no legend); ``n_rows`` fixes the rows axis to 0 .. n_rows."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharey="row")
    for label, points in named.items():
        for col, (key, scale) in enumerate((("wall_s", 60.0), ("env_steps", 1e6))):
            x = [p[key] / scale for p in points]
            axes[0, col].plot(x, [p["rows_at_target"] for p in points], marker="o",
                              label=label or None)
            axes[1, col].plot(x, [p["mean_error_cm"] for p in points], marker="o",
                              label=label or None)
    for col, label in enumerate(("wall clock (min)", "env steps (M)")):
        axes[1, col].set(xlabel=label, yscale="log")
        if n_rows is not None:
            axes[0, col].set(ylim=(-0.5, n_rows + 0.5))
    axes[0, 0].set(ylabel="rows at the target")
    axes[1, 0].set(ylabel="mean landing error (cm)")
    if any(named):
        axes[0, 0].legend(fontsize="small")
    fig.tight_layout()
    return fig


def load_eval(eval_json) -> dict:
    return json.loads(Path(eval_json).read_text())


def load_trajectory(csv_path) -> dict[str, np.ndarray]:
    """A trajectory CSV written by ``eval.py --csv`` as named columns."""
    data = np.genfromtxt(csv_path, delimiter=",", names=True)
    return {name: np.asarray(data[name]) for name in data.dtype.names}


def plot_trajectories(csv_paths, ax=None):
    """x-z torso paths of several episodes."""
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 3))
    for path in csv_paths:
        tr = load_trajectory(path)
        ax.plot(tr["x"], tr["z"], label=Path(path).stem)
    ax.set(xlabel="x (m)", ylabel="z (m)", aspect="equal")
    ax.legend(fontsize=7)
    return ax.figure


def plot_takeoff_torques(csv_path, window: float = 0.15):
    """Fore- and hind-limb torques in the first ``window`` seconds after the start."""
    tr = load_trajectory(csv_path)
    keep = tr["t"] <= window
    fig, ax = plt.subplots(figsize=(7, 3))
    fore = np.stack([tr[f"torque_{i}"] for i in range(8)], axis=1)
    ax.plot(tr["t"][keep], fore[keep], color="tab:orange", lw=0.8)
    ax.plot(tr["t"][keep], tr["torque_8"][keep], color="tab:red", lw=2, label="femur")
    ax.set(xlabel="t (s)", ylabel="torque (N m)", title="take-off torques (orange: forelimbs)")
    ax.legend()
    return fig


def plot_landing_errors(summary: list[dict]):
    """Mean (bar) and max (tick) landing error per (type, distance), with the 3% line."""
    fig, ax = plt.subplots(figsize=(max(5, 0.8 * len(summary)), 3.5))
    # the height goes into the label only where it varies (older eval files have no height)
    heights = len({r.get("height_m") for r in summary}) > 1
    labels = [f"{r['type']}\n{100 * r['distance_m']:.0f} cm"
              + (f"\nh {100 * r['height_m']:.0f} cm" if heights else "") for r in summary]
    x = np.arange(len(summary))
    ax.bar(x, [r["mean_error_cm"] for r in summary], color="tab:blue", label="mean")
    ax.plot(x, [r["max_error_cm"] for r in summary], "k_", ms=20, label="max")
    ax.plot(x, [100 * SUCCESS_ERROR * r["distance_m"] for r in summary], "r--", label="3% of distance")
    ax.set_xticks(x, labels)
    ax.set(ylabel="landing error (cm)")
    ax.legend()
    fig.tight_layout()
    return fig


def plot_roll(csv_by_label: dict[str, str | Path]):
    """Roll angle over the jump, one line per policy (e.g. JCA and JCA*)."""
    fig, ax = plt.subplots(figsize=(7, 3))
    for label, path in csv_by_label.items():
        tr = load_trajectory(path)
        ax.plot(tr["t"], np.degrees(tr["roll"]), label=label)
    ax.set(xlabel="t (s)", ylabel="roll (deg)")
    ax.legend()
    return fig


def energy_table(evals: dict[str, dict]) -> list[dict]:
    """Mean energy total and per 10 cm travelled for each evaluation (label -> eval JSON data)."""
    rows = []
    for label, report in evals.items():
        eps = report["episodes"]
        rows.append({"policy": label, "episodes": len(eps),
                     "energy_j": float(np.mean([e["energy_j"] for e in eps])),
                     "travelled_m": float(np.mean([e["travelled_m"] for e in eps])),
                     "energy_per_10cm_j": float(np.nanmean([e["energy_per_10cm_j"] for e in eps]))})
    return rows


def energy_saving_pct(jump: dict, walk: dict) -> float:
    """How much less energy per 10 cm the jump uses than the walk (rows of energy_table), %."""
    return 100.0 * (1.0 - jump["energy_per_10cm_j"] / walk["energy_per_10cm_j"])


def energy_saving_text(jump: dict, walk: dict) -> str:
    saving = energy_saving_pct(jump, walk)
    return (f"jumping uses {abs(saving):.1f}% {'less' if saving >= 0 else 'more'} energy per 10 cm "
            "than walking")


def posture_table(evals: dict[str, dict]) -> list[dict]:
    """Roll, pitch and flips per evaluation (label -> eval JSON data): the flip problem."""
    rows = []
    for label, report in evals.items():
        eps = report["episodes"]
        roll = np.array([e["max_roll_deg"] for e in eps])
        pitch = np.array([e["max_pitch_deg"] for e in eps])
        rows.append({"policy": label, "episodes": len(eps),
                     "max_roll_deg_mean": float(np.mean(roll)), "max_roll_deg_max": float(
                         np.max(roll)), "max_pitch_deg_mean": float(np.mean(pitch)),
                     "flips": int(sum(bool(e["flipped"]) for e in eps))})
    return rows


def plot_energy(rows: list[dict]):
    fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3))
    names = [r["policy"] for r in rows]
    a.bar(names, [r["energy_j"] for r in rows])
    a.set(ylabel="energy per episode (J)")
    b.bar(names, [r["energy_per_10cm_j"] for r in rows], color="tab:green")
    b.set(ylabel="energy per 10 cm (J)")
    fig.tight_layout()
    return fig


def falls_short(row: dict, min_cover: float) -> bool:
    """Whether a row of the energy command cannot stand for travelling its distance
    (``energy.shortfalls`` says why), from the row alone: a flip, a divergence, or an episode
    that covered under ``min_cover`` of the distance."""
    return bool(row["flips"] or row["diverged"] or row["min_cover"] < min_cover)


def plot_energy_comparison(report: dict):
    """The energy per 10 cm of the nominal distance of each row of a ``python -m
    locust_mjx.evaluate.energy --json`` report, with its 95% interval, grouped by distance. A
    row that makes its savings not meaningful (an episode flipped, diverged or covered under the
    report's ``min_cover`` of the distance) is hatched."""
    rows = report["rows"]
    distances = sorted({r["distance_m"] for r in rows})
    series = list(dict.fromkeys((r["policy"], r["task"]) for r in rows))
    fig, ax = plt.subplots(figsize=(max(5, 1.6 * len(distances) * len(series) / 2), 3.5))
    width = 0.8 / len(series)
    for k, (policy, task) in enumerate(series):
        for j, d in enumerate(distances):
            row = next((r for r in rows if (r["policy"], r["task"], r["distance_m"])
                        == (policy, task, d)), None)
            if row is None:
                continue
            short = falls_short(row, report["min_cover"])
            ax.bar(j + (k - (len(series) - 1) / 2) * width, row["energy_per_nominal_10cm_j"],
                   width, yerr=row["energy_per_nominal_10cm_ci95_j"], capsize=3,
                   color=f"C{k}", hatch="//" if short else None,
                   label=f"{policy} ({task})" if j == 0 else None)
    ax.set_xticks(range(len(distances)), [f"{100 * d:.0f} cm" for d in distances])
    ax.set(ylabel="energy per 10 cm of distance (J)",
           title=f"hatched: an episode flipped or covered < {100 * report['min_cover']:.0f}%")
    ax.legend()
    fig.tight_layout()
    return fig


def meets_target(row: dict) -> bool:
    """A summary row (evaluation.summarize) at the accuracy target (metrics.at_target)."""
    # a diverged episode is no landing: it fails its row as a flip does
    return bool(at_target(row["mean_error_pct"] / 100, row["max_error_cm"] / 100,
                          row["flips"] + row.get("diverged", 0), row["hits"]))


def _opt(value, spec: str) -> str:
    """A cell of a field that older eval files lack (None, or nan where it was not measured)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return spec.format(value)


def _cm(value, spec: str = ".0f") -> str:
    return "-" if value is None else f"{100 * value:{spec}} cm"


# the task fields of a summary row, beside type and distance, with their column names
TASK_COLUMNS = (("height_m", "height"), ("depth_m", "depth"), ("obstacle_x_m", "obstacle x"),
                ("lateral_m", "sideways target"))


def _task_field(row: dict, key: str):
    """A task field of a summary row; a file from before sideways targets had every target
    straight ahead, and older ones lack other fields (None)."""
    return row.get(key, 0.0 if key == "lateral_m" else None)


# columns of summary fields that eval files from before link contacts lack: a table of such a
# file leaves them out, so that it reads as it did when it was written
NEWER_COLUMNS = (("mean_error_ci95_cm", "95% interval"), ("mean_touchdown_error_cm", "touch-down error"),
                 ("leg_hits", "leg hits"), ("diverged", "diverged"))


def accuracy_table_markdown(summary: list[dict]) -> str:
    """The evaluation summary as the markdown table of the README and docs/results.md. An
    obstacle's depth and position get columns where they vary; fields that older eval files
    lack (height, overshoot) show as "-", and the columns of :data:`NEWER_COLUMNS` appear
    where the file has them."""
    extra = [(key, name) for key, name in TASK_COLUMNS[1:]  # height always has its column
             if len({_task_field(r, key) for r in summary}) > 1]
    newer = {key for key, _ in NEWER_COLUMNS if any(key in r for r in summary)}
    head = (["type", "distance", "height"] + [name for _, name in extra]
            + ["episodes", "mean error"] + (["95% interval"] if "mean_error_ci95_cm" in newer else [])
            + ["max error", "mean error / distance", "mean overshoot"]
            + (["touch-down error"] if "mean_touchdown_error_cm" in newer else [])
            + ["successful episodes", "flips", "torso hits"]
            + (["leg hits"] if "leg_hits" in newer else [])
            + (["diverged"] if "diverged" in newer else []) + ["at target"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in summary:
        over = r.get("mean_overshoot_cm")
        cells = ([r["type"], _cm(r["distance_m"]), _cm(r.get("height_m"))]
                 + [_cm(_task_field(r, key)) for key, _ in extra]
                 + [str(r["episodes"]), f"{r['mean_error_cm']:.2f} cm"]
                 + ([_opt(r.get("mean_error_ci95_cm"), "+-{:.2f} cm")]
                    if "mean_error_ci95_cm" in newer else [])
                 + [f"{r['max_error_cm']:.2f} cm", f"{r['mean_error_pct']:.1f}%",
                    "-" if over is None else f"{over:+.2f} cm"]
                 + ([_opt(r.get("mean_touchdown_error_cm"), "{:.2f} cm")]
                    if "mean_touchdown_error_cm" in newer else [])
                 + [f"{round(100 * r['success_rate'])}%", str(r["flips"]),
                    # files from before link contacts counted the torso's hits alone
                    str(r.get("torso_hits", r["hits"]))]
                 + ([_opt(r.get("leg_hits"), "{}")] if "leg_hits" in newer else [])
                 + ([_opt(r.get("diverged"), "{}")] if "diverged" in newer else [])
                 + ["yes" if meets_target(r) else "no"])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _task_key(row: dict) -> tuple:
    return (row["type"], row["distance_m"], *(_task_field(row, key) for key, _ in TASK_COLUMNS))


def miss_components_markdown(summaries: dict[str, list[dict]]) -> str:
    """Per task, for each labelled eval summary: the mean landing error and the miss split along
    x (mean overshoot, standard deviation) and across it (mean sideways miss, standard
    deviation); a task a file lacks shows as "-". Needs summaries written since eval.py splits
    the miss (a ValueError names an older one)."""
    for label, rows in summaries.items():
        if any("lateral_sd_cm" not in r for r in rows):
            raise ValueError(f"{label}: this eval summary predates the split of the miss; rerun "
                             "eval.py --json")
    keyed = [{_task_key(r): r for r in rows} for rows in summaries.values()]
    tasks = list(dict.fromkeys(k for rows in keyed for k in rows))
    varying = [i for i in range(len(TASK_COLUMNS)) if len({k[2 + i] for k in tasks}) > 1]
    head = ["type", "distance"] + [TASK_COLUMNS[i][1] for i in varying]
    for label in summaries:
        head += [f"{label}: mean error", "along x: mean", "along x: sd", "across: mean",
                 "across: sd"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in tasks:
        cells = [key[0], _cm(key[1])] + [_cm(key[2 + i]) for i in varying]
        for rows in keyed:
            r = rows.get(key)
            cells += (["-"] * 5 if r is None else
                      [f"{r['mean_error_cm']:.2f} cm", f"{r['mean_overshoot_cm']:+.2f} cm",
                       f"{r['along_sd_cm']:.2f} cm", f"{r['lateral_mean_cm']:+.2f} cm",
                       f"{r['lateral_sd_cm']:.2f} cm"])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def episode_shift(a: dict, b: dict) -> dict:
    """How two evaluations of the same grid and seeds (eval.py --json files, loaded) differ: the
    per-episode change of the landing error (median, 90th percentile, largest, how many
    episodes are identical), the episodes whose success or flip verdict changes, the largest
    change of a row's mean error, and the rows whose at-target verdict changes."""
    def key(e):
        return e["task"]["kind"], e["task"]["distance"], e["seed"]

    eps_a, eps_b = ({key(e): e for e in x["episodes"]} for x in (a, b))
    if eps_a.keys() != eps_b.keys():
        raise ValueError("the two evaluations hold different episodes (grid or seeds)")
    diff = np.array([abs(eps_a[k]["error_cm"] - eps_b[k]["error_cm"]) for k in eps_a])
    rows_a, rows_b = ({(r["type"], r["distance_m"]): r for r in x["summary"]} for x in (a, b))
    return {"episodes": len(diff), "identical": int(np.sum(diff == 0)),
            "median_cm": float(np.median(diff)), "p90_cm": float(np.percentile(diff, 90)),
            "max_cm": float(diff.max()),
            "success_changed": sum(eps_a[k]["success"] != eps_b[k]["success"] for k in eps_a),
            "flip_changed": sum(eps_a[k]["flipped"] != eps_b[k]["flipped"] for k in eps_a),
            "row_mean_max_cm": max(abs(rows_a[k]["mean_error_cm"] - rows_b[k]["mean_error_cm"])
                                   for k in rows_a),
            "rows_at_target_changed": sum(meets_target(rows_a[k]) != meets_target(rows_b[k])
                                          for k in rows_a)}


def comparison_table_markdown(final: dict) -> str:
    """The final table of ``python -m locust_mjx.evaluate.comparison`` (its ``final.json``)."""
    lines = ["| learner | seeds | rows at the target | grid mean error (cm) | landings over "
             "3 cm | flips per 100 jumps (95% interval) | largest roll / pitch |",
             "|---|---|---|---|---|---|---|"]
    picked = set(final.get("picked", {}).values())
    for algo, r in final["learners"].items():
        lo, hi = r["flips_per_100_ci95"]
        name = f"{algo} (picked)" if algo in picked else algo
        lines.append(f"| {name} | {r['seeds']} | {r['rows_at_target_mean']:.1f} +- "
                     f"{r['rows_at_target_std']:.1f} of {r['rows']} | {r['grid_mean_cm_mean']:.2f} +- "
                     f"{r['grid_mean_cm_std']:.2f} | {r['over_3cm']} / {r['jumps']} | "
                     f"{r['flips_per_100']:.1f} ({lo:.1f}-{hi:.1f}) | {r['max_roll_deg']:.0f} / "
                     f"{r['max_pitch_deg']:.0f} deg |")
    return "\n".join(lines) + "\n"


def plot_flip_study(final: dict):
    """The flips per 100 jumps of each learner (each seed a dot) and the median |roll| and
    |pitch| over the episode with their band, from a comparison's ``final.json``."""
    low, high = final.get("band", (10, 90))
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(13, 3.6))
    names = list(final["learners"])
    for k, algo in enumerate(names):
        r = final["learners"][algo]
        lo, hi = r["flips_per_100_ci95"]
        a.bar(k, r["flips_per_100"], color=f"C{k}",
              yerr=[[r["flips_per_100"] - lo], [hi - r["flips_per_100"]]], capsize=4)
        per_seed = [100 * s["flips"] / s["jumps"] for s in final["runs"][algo]]
        a.plot([k] * len(per_seed), per_seed, "k.", ms=5)
        curves = final["posture"][algo]
        for ax, name in ((b, "roll"), (c, "pitch")):
            ax.plot(curves["t_s"], curves[name]["median"], color=f"C{k}", label=algo)
            ax.fill_between(curves["t_s"], curves[name]["low"], curves[name]["high"],
                            color=f"C{k}", alpha=0.2)
    a.set_xticks(range(len(names)), names)
    a.set(ylabel="flips per 100 jumps", title="bar: all seeds (95% interval); dots: each seed")
    for ax, name in ((b, "roll"), (c, "pitch")):
        ax.set(xlabel="time in the episode (s)", ylabel=f"|{name}| (deg)",
               title=f"median, {low}-{high}% band")
    b.legend()
    fig.suptitle(f"{final['jumps_per_seed']} jumps per seed: {', '.join(final['types'])} at "
                 f"{', '.join(f'{100 * d:.0f}' for d in final['distances'])} cm, seeds "
                 f"{final['first_seed']}-{final['first_seed'] + final['seeds'] - 1}")
    fig.tight_layout()
    return fig


def load_comparison(cmp_dir) -> dict:
    """A comparison's ``final.json`` (``python -m locust_mjx.evaluate.comparison``)."""
    return json.loads((Path(cmp_dir) / "final.json").read_text())
