"""The command line of eval.py: options, the table, and the output files."""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from locust_mjx.env import scene
from locust_mjx.env.config import PhysicsRanges
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate import html_view, plots
from locust_mjx.evaluate.aim import AIM_NAME, Aim
from locust_mjx.evaluate.analysis import accuracy_table_markdown
from locust_mjx.evaluate.evaluation import (
    check_seeds,
    env_config_of,
    grid_line,
    grid_tasks,
    landings_over,
    report,
    run_grid,
    summarize,
)
from locust_mjx.learn.policy import Policy, PolicyError
from locust_mjx.robot import render


@dataclass
class EvalConfig:
    path: Annotated[Path, tyro.conf.Positional]
    """a run directory or an exported policy directory"""
    types: tuple[str, ...] = ("over",)
    """task types: flat, over, down, up"""
    distances: tuple[float, ...] = (0.5,)
    """target distances, m"""
    heights: tuple[float, ...] = (0.06,)
    """obstacle / platform heights, m"""
    depths: tuple[float, ...] = (0.06,)
    """obstacle depths along x, m (over)"""
    obstacle_xs: tuple[float, ...] | None = None
    """obstacle centre (over) or platform near edge (up), m (default: the published layout, the
    obstacle centred at 0.2, the platform's edge at 0.3)"""
    laterals: tuple[float, ...] = (0.0,)
    """sideways target offsets (y), m; 0: straight ahead"""
    seeds: int = 3
    """noisy initial states per task"""
    first_seed: int = 0
    """seed of the first noisy start (seeds first_seed .. first_seed+seeds-1): starts apart from
    the shipped tables' 0, 1, ..., e.g. to choose between policies on episodes the reported table
    does not hold"""
    hold_steps: int | None = None
    """control steps at the start in which the hold PD drives the joints to the home crouch
    before the policy acts (default: the policy's own, from the env config it was trained with)"""
    aim: bool = False
    """show the policy targets moved by its directory's aim.json, an aim correction fitted by
    python -m locust_mjx.evaluate.aim_fit; landings are measured from the real targets"""
    aim_file: Path | None = None
    """another aim file to use instead of the policy directory's aim.json (implies --aim)"""
    mass_scale: float = 1.0
    """physics to evaluate under (docs/robustness.md): factor on every robot body's mass and
    inertia"""
    friction: float = 0.9
    """sliding friction of the feet, floor, obstacles and platforms (the model's: 0.9)"""
    motor_scale: float = 1.0
    """factor on every motor's torque per unit action"""
    damping_scale: float = 1.0
    """factor on the damping of the 9 motor joints"""
    armature_scale: float = 1.0
    """factor on the armature of the 9 motor joints"""
    latency_steps: int = 0
    """control steps between the policy's action and the motors (0 or 1)"""
    json: Path | None = None
    """write every episode and the summary here"""
    overwrite: bool = False
    """allow replacing existing output files (the JSON, the video, the HTML replay, and this
    grid's plots and CSVs)"""
    video: Path | None = None
    """write a GIF of the first episode here (rendered offscreen)"""
    video_stride: int = 3
    """control steps per GIF frame, each frame shown for as long as its steps last (3: a jump
    of 1.5 s in 50 frames of 30 ms; 10 keeps an 8 s walk to 80; browsers show frames under 20
    ms slower than real time)"""
    video_size: tuple[int, int] = (480, 320)
    """width and height of the GIF's frames, pixels (at most the scene's offscreen buffer,
    1280 x 720)"""
    plots: Path | None = None
    """write PNGs of each task's first episode here: x-z path, torques, roll and pitch"""
    csv: Path | None = None
    """write each episode's trajectory and torques as CSV files here"""
    viewer: bool = False
    """replay the first episode in the interactive MuJoCo viewer (needs a display)"""
    html: Path | None = None
    """write one self-contained HTML file here that replays every episode in 3D in a browser,
    offline (needs the html extra: pip install -e '.[html]'; docs/eval.md)"""
    html_compare: Path | None = None
    """with --html: another run or policy directory, replayed on the same tasks and seeds (without
    --aim's correction) and shown beside each episode"""

    def physics(self) -> PhysicsRanges:
        """The fixed physics of the options."""
        return PhysicsRanges.fixed(mass_scale=self.mass_scale, friction=self.friction,
                                   motor_scale=self.motor_scale, damping_scale=self.damping_scale,
                                   armature_scale=self.armature_scale,
                                   latency_steps=self.latency_steps)

    @property
    def seed_range(self) -> range:
        """The noisy starts each task is run from."""
        return range(self.first_seed, self.first_seed + self.seeds)


def run(cfg: EvalConfig) -> int:
    for out in (cfg.json, cfg.video, cfg.html):
        if out is not None and out.exists() and not cfg.overwrite:
            print(f"eval.py: {out} exists; pass --overwrite to replace it", file=sys.stderr)
            return 2
    try:
        check_seeds(cfg.seeds, cfg.first_seed)
        check_html_options(cfg)
        if cfg.video_stride < 1:
            raise ValueError(f"--video-stride must be at least 1 control step, not {cfg.video_stride}")
        if cfg.video is not None:
            check_video_size(cfg.video_size)
        policy = Policy(cfg.path)
        other = Policy(cfg.html_compare) if cfg.html_compare is not None else None
        tasks = grid_tasks(cfg.types, cfg.distances, cfg.heights, cfg.depths, cfg.obstacle_xs,
                           cfg.laterals)
        if cfg.plots is not None or cfg.csv is not None:
            check_names_differ(tasks)
        clash = [] if cfg.overwrite else existing_outputs(cfg, tasks)
        if clash:
            more = (f" (and {len(clash) - 1} more of this grid's files); pass --overwrite to "
                    "replace them" if len(clash) > 1 else "; pass --overwrite to replace it")
            print(f"eval.py: {clash[0]} exists{more}", file=sys.stderr)
            return 2
        aim_path = cfg.aim_file or (policy.directory / AIM_NAME if cfg.aim else None)
        aim = Aim.load(aim_path) if aim_path is not None else None
        if aim is not None:
            axes = "along x and across" if aim.across else "along x"
            if aim.yaw_gain:
                axes += (f", and across by {aim.yaw_gain:+.3f} x start yaw x distance (the yaw "
                         + ("after the hold)" if aim.yaw_after_hold else "at the reset)"))
            print(f"aim correction: {aim_path} (fitted in {aim.fitted.get('simulator', '?')}, "
                  f"{axes})")
            warn_seed_overlap(aim, cfg.seed_range)
        env_cfg = env_config_of(policy, cfg.physics())
        if cfg.hold_steps is not None:
            if aim is not None and cfg.hold_steps != env_cfg.hold_steps:
                print(f"eval.py: warning: the aim was fitted with the policy's own hold of "
                      f"{env_cfg.hold_steps} steps, not the {cfg.hold_steps} of --hold-steps",
                      file=sys.stderr)
            env_cfg = dataclasses.replace(env_cfg, hold_steps=cfg.hold_steps)  # checks the range
        episodes = run_grid(policy, tasks, cfg.seeds, env_cfg, aim=aim, first_seed=cfg.first_seed)
        other_episodes = run_grid(other, tasks, cfg.seeds, other_env_config(cfg, other),
                                  first_seed=cfg.first_seed) if other is not None else None
    except (PolicyError, ValueError) as err:
        print(f"eval.py: {err}", file=sys.stderr)
        return 2
    summary, over = summarize(episodes), landings_over(episodes)
    print(accuracy_table_markdown(summary))
    print(grid_line(summary, over))
    write_outputs(cfg, episodes, env_cfg.control_dt)
    if cfg.html is not None and save_html(cfg, episodes, other_episodes) != 0:
        return 2
    for what, where in (("plots (x-z path, torques, roll and pitch of each task's first episode)",
                         cfg.plots), ("CSV of every episode", cfg.csv), ("GIF of the first episode",
                                                                           cfg.video)):
        if where is not None:
            print(f"wrote the {what}: {where}")
    if cfg.json is not None:
        print(f"wrote every episode and the summary: {cfg.json}")
        cfg.json.parent.mkdir(parents=True, exist_ok=True)
        cfg.json.write_text(json.dumps(report(cfg.path, env_cfg, episodes, aim), indent=2))
    return 0


def check_video_size(size: tuple[int, int]) -> None:
    """Refuse a GIF frame size the scene's offscreen buffer cannot render, before any episode."""
    vis = scene.load_model().vis.global_
    width, height = size
    if min(size) < 16 or width > vis.offwidth or height > vis.offheight:
        raise ValueError(f"--video-size {width} {height}: each side must be at least 16 pixels and "
                         f"at most the scene's offscreen buffer, {vis.offwidth} x {vis.offheight}")


def check_html_options(cfg: EvalConfig) -> None:
    """Refuse --html options that cannot work, before any episode runs."""
    if cfg.html_compare is not None and cfg.html is None:
        raise ValueError("--html-compare needs --html: the comparison is drawn in the HTML replay")
    if cfg.html is not None:
        if cfg.html.is_dir():
            raise ValueError(f"--html {cfg.html} is a directory: give the HTML file's name")
        html_view.require_viser()


def other_env_config(cfg: EvalConfig, other: Policy):
    """The compared policy's own env config, under the options' physics and hold."""
    env_cfg = env_config_of(other, cfg.physics())
    if cfg.hold_steps is not None:
        env_cfg = dataclasses.replace(env_cfg, hold_steps=cfg.hold_steps)
    return env_cfg


def save_html(cfg: EvalConfig, episodes, other_episodes) -> int:
    mine = html_view.Run(str(cfg.path), episodes)
    theirs = (html_view.Run(str(cfg.html_compare), other_episodes)
              if other_episodes is not None else None)
    try:
        size = html_view.write_html(cfg.html, mine, theirs)
    except html_view.HtmlViewError as err:
        print(f"eval.py: {err}", file=sys.stderr)
        return 2
    print(f"wrote the 3D replay of every episode: {cfg.html} ({size / 1e6:.1f} MB)")
    return 0


def warn_seed_overlap(aim: Aim, mine: range) -> None:
    """Say so when a CPU-fitted aim saw some of the episodes (seeds ``mine``) this run
    measures: those rows are then not a test of the correction on unseen starts."""
    fitted = aim.cpu_seeds()
    shared = [s for s in mine if s in fitted]
    if shared:
        print(f"eval.py: warning: the aim was fitted in CPU MuJoCo on seeds {fitted.start}-"
              f"{fitted.stop - 1}, {len(shared)} of this run's seeds {mine.start}-{mine.stop - 1} "
              "among them: those episodes are the fit's own (refit with "
              "python -m locust_mjx.evaluate.aim_fit --simulator cpu --seed 1000)", file=sys.stderr)


def episode_name(task: FixedTask, seed: int) -> str:
    """File stem of an episode's plots and CSV. Depth, obstacle position and sideways offset
    appear only where they differ from the default task, so that the usual names (the
    notebooks' paths) stay as they were. Values are rounded to the cm: tasks closer than that
    share a name (:func:`check_names_differ`)."""
    default = FixedTask()
    parts = [task.kind, f"d{task.distance:.2f}"]
    if task.lateral != default.lateral:
        parts.append(f"y{task.lateral:+.2f}")
    parts.append(f"h{task.height:.2f}")
    if task.depth != default.depth:
        parts.append(f"depth{task.depth:.2f}")
    if task.obstacle_x != default.obstacle_x:
        parts.append(f"ox{task.obstacle_x:.2f}")
    return "_".join([*parts, f"s{seed}"])


def check_names_differ(tasks: list[FixedTask]) -> None:
    """Refuse a grid whose plot or CSV files would overwrite each other."""
    names: dict[str, FixedTask] = {}
    for task in tasks:
        name = episode_name(task, 0)
        if name in names:
            raise ValueError(f"tasks {names[name]} and {task} would write the same plot and CSV "
                             f"files ({name}): they differ by less than a centimetre")
        names[name] = task


def existing_outputs(cfg: EvalConfig, tasks: list[FixedTask]) -> list[Path]:
    """The plot and CSV files of this grid that are already there (each task's plots are of its
    first seed; every episode has a CSV)."""
    found = []
    if cfg.csv is not None and cfg.csv.is_dir():
        found += [path for t in tasks for s in cfg.seed_range
                  if (path := cfg.csv / f"{episode_name(t, s)}.csv").exists()]
    if cfg.plots is not None and cfg.plots.is_dir():
        stems = tuple(f"{episode_name(t, cfg.first_seed)}_" for t in tasks)
        found += sorted(p for p in cfg.plots.iterdir() if p.name.startswith(stems))
    return found


def write_outputs(cfg: EvalConfig, episodes, control_dt: float) -> None:
    if cfg.plots is not None:
        seen = set()
        for ep in episodes:
            if ep.task not in seen:
                seen.add(ep.task)
                plots.save_episode_plots(cfg.plots, episode_name(ep.task, ep.seed), ep.trajectory,
                                         ep.layout, ep.layout.target_pos, ep.metrics,
                                         f"{ep.task.kind} {100 * ep.task.distance:.0f} cm, "
                                         f"seed {ep.seed}")
    if cfg.csv is not None:
        for ep in episodes:
            plots.save_csv(cfg.csv / f"{episode_name(ep.task, ep.seed)}.csv", ep.trajectory)
    if cfg.video is not None or cfg.viewer:
        ep = episodes[0]
        model = scene.load_model()
        data_mocap = _mocap(model, ep.layout)
        model.geom_size[scene.obstacle_geom_id(model)] = ep.layout.box_half
        if cfg.video is not None:
            import imageio.v3 as iio

            stride = cfg.video_stride
            width, height = cfg.video_size
            frames = render.render_sequence(model, ep.trajectory["qpos"][::stride], "side",
                                            width=width, height=height, mocap_pos=data_mocap)
            cfg.video.parent.mkdir(parents=True, exist_ok=True)
            iio.imwrite(cfg.video, frames, duration=1000 * control_dt * stride, loop=0)
        if cfg.viewer:
            render.view_sequence(model, ep.trajectory["qpos"], data_mocap, dt=control_dt)


def _mocap(model, lay):
    mocap = np.zeros((model.nmocap, 3))
    obstacle, target = scene.mocap_ids(model)
    mocap[obstacle], mocap[target] = lay.box_pos, lay.target_pos
    return mocap
