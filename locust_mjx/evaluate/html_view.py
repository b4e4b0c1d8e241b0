"""``eval.py --html``: the evaluation's episodes as one self-contained HTML file, replayed in 3D
by viser's standalone viewer (time slider, play/pause, speed, orbit and zoom), with a chooser
over the episodes; ``--html-compare`` puts another run's episode of the same task and start
beside each one.

Each episode is recorded as a viser scene: the model's geoms (:mod:`locust_mjx.evaluate.html_scene`),
then the poses of the robot's bodies at about 30 frames a second, from CPU MuJoCo's forward
kinematics of the recorded ``qpos``. The page holding the recordings is
:mod:`locust_mjx.evaluate.html_page`'s. viser is the optional ``html`` extra.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locust_mjx.env import scene
from locust_mjx.evaluate import html_page
from locust_mjx.evaluate import html_scene as hs
from locust_mjx.evaluate.evaluation import Episode

INSTALL_HINT = "pip install -e '.[html]'"
FRAMES_PER_S = 30
END_HOLD_S = 0.5  # the rest pose stays this long before the replay loops
LANE_Y = 0.4  # m: --html-compare's two runs, this far either side of the x axis


class HtmlViewError(ValueError):
    """An HTML replay that cannot be written; the message says why."""


def require_viser() -> None:
    """Fail before any episode runs where the ``html`` extra is missing."""
    try:
        import viser  # noqa: F401
    except ImportError:
        raise HtmlViewError(f"--html needs viser, the optional 'html' extra: {INSTALL_HINT}") from None


@dataclass(frozen=True)
class Run:
    """One run's episodes and the name the page shows for it."""

    name: str
    episodes: list[Episode]


def pair_episodes(run: Run, other: Run | None) -> list[list[tuple[str, Episode]]]:
    """Per episode of ``run``, the (name, episode) of each lane: its own, and ``other``'s of the
    same task and seed where one is compared."""
    if other is None:
        return [[(run.name, ep)] for ep in run.episodes]
    theirs = {(ep.task, ep.seed): ep for ep in other.episodes}
    pairs = []
    for ep in run.episodes:
        match = theirs.get((ep.task, ep.seed))
        if match is None:
            raise HtmlViewError(f"{other.name} has no episode of {ep.task} from seed {ep.seed} "
                                f"to compare with {run.name}'s")
        pairs.append([(run.name, ep), (other.name, match)])
    return pairs


def task_text(ep: Episode) -> str:
    t = ep.task
    parts = [t.kind, f"{100 * t.distance:.0f} cm"]
    if t.kind != "flat":
        parts.append(f"h {100 * t.height:.0f} cm")
    if t.lateral:
        parts.append(f"y {100 * t.lateral:+.0f} cm")
    return " ".join(parts)


def failures(ep: Episode) -> list[str]:
    m = ep.metrics
    return [name for name, on in (("flip", m.flipped), ("torso hit", m.torso_hit),
                                  ("leg hit", m.leg_hit), ("diverged", m.diverged)) if on]


def outcome_text(ep: Episode) -> str:
    """Landing error and what went wrong, as the chooser shows it."""
    return ", ".join([f"{ep.metrics.error_cm:.1f} cm", *failures(ep)])


def lane_info(name: str, ep: Episode) -> str:
    m = ep.metrics
    verdict = "success" if m.success else "no success"
    return (f"{name}: landed {m.error_cm:.2f} cm from the target ({m.error_pct:.1f}%), "
            f"peak {100 * m.peak_height:.1f} cm, flight {m.flight_s:.2f} s, {verdict}; "
            f"{', '.join(failures(ep)) or 'no flip or hit'}")


def entry(lanes: list[tuple[str, Episode]], data: str) -> dict:
    """An episode's line in the chooser, its lines of detail, and its recording."""
    ep = lanes[0][1]
    outcomes = " | ".join(outcome_text(e) for _, e in lanes)
    return {"label": f"{task_text(ep)} · seed {ep.seed} · {outcomes}",
            "info": [f"{task_text(ep)}, seed {ep.seed}", *(lane_info(n, e) for n, e in lanes)],
            "data": data}


def lane_shifts(n: int) -> list[np.ndarray]:
    if n == 1:
        return [np.zeros(3)]
    return [np.array([0.0, LANE_Y, 0.0]), np.array([0.0, -LANE_Y, 0.0])]


def add_lighting(server) -> None:
    """Lights of their own: viser's default environment map draws the scene nearly white where
    WebGL runs in software (no GPU)."""
    sc = server.scene
    sc.set_up_direction("+z")
    sc.configure_environment_map(None)
    sc.add_light_ambient("/light/ambient", intensity=0.6)
    sc.add_light_directional("/light/sun", intensity=2.0, position=(0.3, -0.6, 1.2))
    sc.add_grid("/floor", width=6.0, height=6.0, cell_size=0.1, section_size=0.5,
                plane_color=(209, 214, 219), plane_opacity=1.0, position=(0.5, 0.0, 0.0))


def place_camera(server, lanes: list[tuple[str, Episode]]) -> None:
    """Beside the jump, looking at the middle of start and target, far enough off to hold both;
    for two lanes, from behind the robots' right, where the lanes stand side by side."""
    d = float(lanes[0][1].layout.target_pos[0])
    server.initial_camera.fov = np.radians(45.0)
    if len(lanes) == 1:
        server.initial_camera.position = (0.5 * d, -(0.5 + 1.1 * d), 0.12 + 0.3 * d)
    else:
        server.initial_camera.position = (-0.35 - 0.5 * d, -(0.85 + d), 0.35 + 0.6 * d)
    server.initial_camera.look_at = (0.5 * d, 0.0, 0.1)


def sample_every(t: np.ndarray) -> int:
    """Control steps per frame drawn: about FRAMES_PER_S a second."""
    step = float(t[1] - t[0]) if len(t) > 1 else 1.0
    return max(1, round(1.0 / (FRAMES_PER_S * step)))


def record(server, model, lanes: list[tuple[str, Episode]]) -> str:
    """One episode as viser's standalone page of its recording, each lane's robot moving on one
    clock."""
    every = sample_every(lanes[0][1].trajectory["t"])
    sc = server.scene
    rec = server.get_scene_serializer()
    add_lighting(server)
    place_camera(server, lanes)
    robots = []
    for (name, ep), shift in zip(lanes, lane_shifts(len(lanes)), strict=True):
        motion = hs.body_motion(model, ep.trajectory["qpos"], ep.trajectory["t"], every, shift)
        prefix = f"/lane{len(robots)}"
        hs.add_task(sc, prefix, model, ep.layout, shift)
        hs.add_markers(sc, prefix, ep, motion, shift)
        handles = hs.add_robot(sc, f"{prefix}/robot", model, motion)
        if len(lanes) > 1:
            # behind the start, above the robot's crouch
            sc.add_label(f"{prefix}/name", name, position=tuple(
                shift + (-0.12, 0.0, float(ep.layout.start_z) + 0.1)))
        sent = {b: (motion.pos[0, b], motion.quat[0, b]) for b in handles}
        robots.append((motion, handles, sent))
    play(rec, robots)
    return rec.as_html()


def play(rec, robots) -> None:
    """The motion, frame by frame: each robot's bodies that moved, at the times they were
    sampled (one clock for every lane: their episodes may end at different times)."""
    frames = [{round(float(t), 6): i for i, t in enumerate(m.t) if i > 0} for m, *_ in robots]
    times = sorted({t for f in frames for t in f})
    now = 0.0  # the replay's clock is the episode's; the scene as built shows the first sample
    for t in times:
        rec.insert_sleep(t - now)
        now = t
        for (motion, handles, sent), index in zip(robots, frames, strict=True):
            if t in index:
                for b, pos, quat in hs.pose_updates(motion, index[t], sent):
                    if pos is not None:
                        handles[b].position = tuple(float(v) for v in pos)
                    if quat is not None:
                        handles[b].wxyz = tuple(float(v) for v in quat)
    rec.insert_sleep(END_HOLD_S)


@contextlib.contextmanager
def quiet_server():
    """A viser server on a free local port, only to record scenes (no page is served), with its
    banner kept off the terminal."""
    import viser

    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield server
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def write_html(path: Path, run: Run, other: Run | None = None) -> int:
    """Write the replay of ``run``'s episodes (beside ``other``'s where given); returns its size
    in bytes."""
    require_viser()
    if not run.episodes:
        raise HtmlViewError("no episode to replay")
    model = scene.load_model()
    entries = []
    for lanes in pair_episodes(run, other):
        # a server of its own: a reused one starts each recording with the last scene's
        # removals, and viser's player then held the robot at its final pose throughout
        with quiet_server() as server:
            html = record(server, model, lanes)
        # every episode's page carries the same viewer: the file keeps one
        try:
            viewer, data = html_page.split_viewer(html)
        except html_page.PageError as err:
            raise HtmlViewError(str(err)) from None
        entries.append(entry(lanes, data))
    title = f"{run.name} vs {other.name}" if other is not None else run.name
    text = html_page.page(viewer, f"locust-mjx replay: {title}", entries)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return len(text.encode("utf-8"))
