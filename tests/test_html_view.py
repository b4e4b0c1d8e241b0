"""eval.py --html, looked at in a real browser: Debian's headless Chromium opens the page, which
draws the robot and moves it between two times of the jump, switches episodes from its chooser,
and fetches nothing; a 12-row evaluation's file stays under a size limit.

The browser is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``), so no
port is opened and no driver package is needed.
"""

from __future__ import annotations

import base64
import io
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from locust_mjx.evaluate import html_view

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results" / "gpu_hold20_300m" / "policy-best"
CHROMIUM = shutil.which("chromium")
MAX_BYTES_12_ROWS = 2_000_000  # the viewer is 0.8 MB; each episode adds about 20 kB
# The grid of the reported tables: 3 types x 4 distances, one start each
GRID = {"types": ("over", "down", "up"), "distances": (0.4, 0.5, 0.6, 0.7)}

needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install -y chromium; "
    ".ci/run installs it): the HTML replay's browser test needs a real browser")


class DevToolsError(RuntimeError):
    """The browser refused a command (e.g. one sent while the page was loading again)."""


MOVE_FDS_AND_EXEC = """import fcntl, os, sys
high = [fcntl.fcntl(int(fd), fcntl.F_DUPFD, 10) for fd in sys.argv[1:3]]
for fd, at in zip(high, (3, 4)):
    os.dup2(fd, at)
os.execv(sys.argv[3], sys.argv[3:])"""


class Browser:
    """Headless Chromium over the DevTools protocol on file descriptors 3 and 4."""

    FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             # WebGL in software (SwiftShader), where a build asks for it to be allowed
             "--enable-unsafe-swiftshader", "--remote-debugging-pipe", "--window-size=900,600")

    def __init__(self):
        self.profile = tempfile.TemporaryDirectory(ignore_cleanup_errors=True)
        child_in, self.to_child = os.pipe()
        self.from_child, child_out = os.pipe()
        # a fresh Python moves the pipe's ends to 3 and 4, where --remote-debugging-pipe wants
        # them, and becomes Chromium (a preexec_fn would run Python in a fork of this
        # process, whose JAX threads make that unsafe)
        self.proc = subprocess.Popen(
            [sys.executable, "-c", MOVE_FDS_AND_EXEC, str(child_in), str(child_out), CHROMIUM,
             *self.FLAGS, f"--user-data-dir={self.profile.name}", "about:blank"],
            pass_fds=(child_in, child_out), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True)  # a group of its own: close() ends its helpers with it
        os.close(child_in)
        os.close(child_out)
        self.buffer, self.next_id, self.session, self.requests = b"", 0, None, []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.call("Network.enable")

    def call(self, method: str, timeout: float = 30.0, **params):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params}
        if self.session is not None:
            message["sessionId"] = self.session
        os.write(self.to_child, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._read(deadline, method)
            if reply.get("method") == "Network.requestWillBeSent":
                self.requests.append(reply["params"]["request"]["url"])
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise DevToolsError(f"{method}: {reply['error']}")
                return reply["result"]

    def _read(self, deadline: float, method: str) -> dict:
        while b"\0" not in self.buffer:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self.from_child], [], [], max(left, 0))
            assert ready, f"chromium did not answer {method} in time"
            chunk = os.read(self.from_child, 1 << 20)
            assert chunk, "chromium exited"
            self.buffer += chunk
        raw, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(raw)

    def js(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=True)
        assert "exceptionDetails" not in result, result["exceptionDetails"]
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                if self.js(expression):
                    return
            except DevToolsError:  # asked while the page was being replaced
                pass
            assert time.monotonic() < deadline, f"the page never had {expression}"
            time.sleep(0.2)

    def screenshot(self, path: Path) -> np.ndarray:
        import imageio.v3 as iio

        png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        path.write_bytes(png)
        return iio.imread(io.BytesIO(png))[..., :3].astype(int)

    def close(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)  # Chromium and the helpers it started
        self.proc.wait()
        self.profile.cleanup()


TIME_INPUT = "document.querySelector('.mantine-NumberInput-input')"
FRAMES = ("new Promise(done => { let n = 0; const f = () => ++n >= 4 ? done(n) : "
          "requestAnimationFrame(f); requestAnimationFrame(f); })")


def open_page(browser: Browser, path: Path, episode: int) -> None:
    browser.call("Page.navigate", url="about:blank")  # a new fragment alone loads nothing
    browser.call("Page.navigate", url=f"{path.as_uri()}#episode={episode}")
    browser.wait_for(f"!!document.querySelector('canvas') && !!{TIME_INPUT}")
    # viser's note that WebGL runs in software covers part of the scene: out of the pictures
    browser.js("(() => { const s = document.createElement('style'); s.textContent = "
               "'.mantine-Notifications-root { display: none !important; }'; "
               "document.head.appendChild(s); return true; })()")


def show_time(browser: Browser, seconds: float) -> None:
    """Type a time into the viewer's time field, as a person would; twice, since the first one
    also pauses the replay, which until then keeps rewriting the field."""
    for _ in range(2):
        browser.js(f"(() => {{ const e = {TIME_INPUT}; e.focus(); e.select(); return true; }})()")
        browser.call("Input.insertText", text=f"{seconds}")
        browser.js(FRAMES)


def scene_pixels(browser: Browser, image: np.ndarray) -> np.ndarray:
    """The canvas's pixels, less the episode panel drawn over it."""
    box = browser.js("(() => { const c = document.querySelector('canvas').getBoundingClientRect(),"
                     " p = document.getElementById('locust-panel').getBoundingClientRect();"
                     " return [c.top, c.bottom, c.left, c.right, p.bottom]; })()")
    top, bottom, left, right, panel_bottom = (int(round(v)) for v in box)
    return image[max(top, panel_bottom):bottom, left:right]


def robot_blue(pixels: np.ndarray) -> np.ndarray:
    """Where the robot's blue links are: nothing else in the scene is that blue."""
    r, g, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    return (b > r + 60) & (b > g + 40)


def robot_in(browser: Browser, path: Path, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """A screenshot at ``seconds`` once the robot is drawn in it (software WebGL draws a few
    frames a second): the scene's pixels and the robot's mask."""
    show_time(browser, seconds)
    deadline = time.monotonic() + 20
    while True:
        pixels = scene_pixels(browser, browser.screenshot(path))
        mask = robot_blue(pixels)
        if mask.sum() > 50 or time.monotonic() > deadline:
            return pixels, mask
        time.sleep(0.3)


@pytest.fixture(scope="module")
def episodes():
    """A 12-row evaluation of the shipped policy, one start per row."""
    from locust_mjx.evaluate.evaluation import env_config_of, grid_tasks, run_grid
    from locust_mjx.learn.policy import Policy

    policy = Policy(POLICY)
    tasks = grid_tasks(GRID["types"], GRID["distances"], (0.06,), (0.06,))
    return run_grid(policy, tasks, 1, env_config_of(policy))


@pytest.fixture(scope="module")
def page12(episodes, tmp_path_factory):
    path = tmp_path_factory.mktemp("html") / "jump.html"
    size = html_view.write_html(path, html_view.Run("policy-best", episodes))
    return path, size


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.close()


def test_a_12_row_evaluation_is_one_small_file(page12, episodes):
    path, size = page12
    assert len(episodes) == 12
    assert size == path.stat().st_size
    assert size < MAX_BYTES_12_ROWS, f"{size / 1e6:.2f} MB for 12 rows"
    text = path.read_text()
    assert "<script src=" not in text and "<link " not in text  # everything is inlined


@needs_chromium
def test_the_page_draws_the_robot_and_the_jump_moves_it(page12, browser, tmp_path):
    path, _ = page12
    open_page(browser, path, episode=1)  # over, 50 cm
    early, early_robot = robot_in(browser, tmp_path / "t0.1.png", 0.1)  # the crouch
    late, late_robot = robot_in(browser, tmp_path / "t0.4.png", 0.4)  # in the air
    for pixels, robot in ((early, early_robot), (late, late_robot)):
        assert pixels.std() > 10, "a blank canvas"
        assert robot.sum() > 50, "no robot in the picture"
    assert np.abs(late - early).mean() > 0.3, "the two times look the same"
    x_early, x_late = (np.nonzero(m)[1].mean() for m in (early_robot, late_robot))
    y_early, y_late = (np.nonzero(m)[0].mean() for m in (early_robot, late_robot))
    assert x_late - x_early > 20 and y_early - y_late > 10, "the robot did not jump forward and up"
    info = browser.js("document.getElementById('locust-info').innerText")
    assert "over 50 cm h 6 cm, seed 0" in info and "policy-best: landed" in info
    assert all(url.startswith(("file:", "data:", "blob:")) for url in browser.requests), \
        [u for u in browser.requests if not u.startswith(("file:", "data:", "blob:"))]


@needs_chromium
def test_the_chooser_shows_another_episode(page12, browser, episodes):
    path, _ = page12
    open_page(browser, path, episode=0)
    labels = browser.js("[...document.querySelectorAll('#locust-episode option')]"
                        ".map(o => o.textContent)")
    assert len(labels) == 12 and labels[5].startswith("down 50 cm h 6 cm · seed 0 · ")
    assert f"{episodes[5].metrics.error_cm:.1f} cm" in labels[5]
    browser.js("(() => { const s = document.getElementById('locust-episode'); s.value = '5'; "
               "s.dispatchEvent(new Event('change')); return true; })()")
    browser.wait_for("location.hash === '#episode=5' && document.readyState === 'complete' && "
                     f"!!{TIME_INPUT} && document.getElementById('locust-info').innerText"
                     ".startsWith('down 50 cm')")


@needs_chromium
def test_a_comparison_shows_both_runs(episodes, browser, tmp_path):
    path = tmp_path / "compare.html"
    html_view.write_html(path, html_view.Run("run A", episodes[:2]),
                         html_view.Run("run B", episodes[:2]))
    open_page(browser, path, episode=1)
    info = browser.js("document.getElementById('locust-info').innerText")
    assert "run A: landed" in info and "run B: landed" in info
    _, robot = robot_in(browser, tmp_path / "compare.png", 0.4)
    # two robots, one per lane: two patches of blue, each a robot's links merged by the dilation
    _, patches = ndimage.label(ndimage.binary_dilation(robot, iterations=15))
    assert robot.sum() > 50 and patches == 2


def test_compared_episodes_pair_by_task_and_seed(episodes):
    lanes = html_view.pair_episodes(html_view.Run("a", episodes[:3]),
                                    html_view.Run("b", episodes[2::-1]))
    assert [[e.task for _, e in pair] for pair in lanes] == [[e.task, e.task] for e in episodes[:3]]
    with pytest.raises(html_view.HtmlViewError, match="b has no episode of"):
        html_view.pair_episodes(html_view.Run("a", episodes[:2]), html_view.Run("b", episodes[2:3]))


def test_eval_writes_and_keeps_the_html(tmp_path, capsys):
    from locust_mjx.evaluate.cli import EvalConfig, run

    out = tmp_path / "jump.html"
    cfg = EvalConfig(POLICY, seeds=1, html=out, html_compare=POLICY.parent / "policy")
    assert run(cfg) == 0
    assert f"wrote the 3D replay of every episode: {out}" in capsys.readouterr().out
    assert out.stat().st_size > 0
    before = out.read_bytes()
    assert run(cfg) == 2  # no --overwrite: the file stays
    assert out.read_bytes() == before
    assert f"{out} exists; pass --overwrite" in capsys.readouterr().err


@pytest.mark.parametrize("options, error", [
    ({"html_compare": POLICY}, "--html-compare needs --html"),
    ({"html": Path(tempfile.gettempdir())}, "is a directory"),
    ({"html": Path("x.html"), "html_compare": Path("no/such/run")}, "no/such/run/policy.json is missing"),
])
def test_bad_html_options_are_one_line_errors(options, error, capsys):
    from locust_mjx.evaluate.cli import EvalConfig, run

    assert run(EvalConfig(POLICY, overwrite=True, **options)) == 2
    err = capsys.readouterr().err
    assert error in err and err.count("\n") == 1


def test_without_viser_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "viser", None)  # import viser now fails
    with pytest.raises(html_view.HtmlViewError, match=r"pip install -e '\.\[html\]'"):
        html_view.require_viser()
