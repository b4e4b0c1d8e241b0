"""The page of ``eval.py --html`` round viser's standalone viewer: the viewer's own page (its
JavaScript inlined, as viser's ``as_html`` writes it) holding every episode's recording, and a
panel choosing the episode shown.

viser's viewer plays one recording, the one in ``window.__VISER_EMBED_DATA__`` when the page
loads. The page keeps one copy of the viewer and every episode's recording; a small script run
before the viewer picks the recording named in the address (``#episode=N``), and choosing
another episode in the panel changes the address and reloads the page. Nothing is fetched: the
file opens offline, from disk.
"""

from __future__ import annotations

import json
import re

# as_html's one injected script: the recording (base64) and the viewer's settings
EMBED = re.compile(r'<script>window\.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]*)";'
                   r'window\.__VISER_EMBED_CONFIG__=\{[^}]*\};</script>')

# Runs before the viewer's module script (deferred): the episode in the address, else the first
PICK_JS = """(function () {
  var eps = JSON.parse(document.getElementById("locust-episodes").textContent);
  var m = /episode=(\\d+)/.exec(location.hash);
  var i = m ? Math.min(parseInt(m[1], 10), eps.length - 1) : 0;
  window.__LOCUST_REPLAY__ = {episodes: eps, index: i};
  window.__VISER_EMBED_DATA__ = eps[i].data;
  window.__VISER_EMBED_CONFIG__ = {darkMode: false};
})();"""

PANEL_JS = """(function () {
  var r = window.__LOCUST_REPLAY__, sel = document.getElementById("locust-episode");
  r.episodes.forEach(function (e, k) {
    var o = document.createElement("option");
    o.value = String(k); o.textContent = e.label; sel.appendChild(o);
  });
  sel.value = String(r.index);
  var info = document.getElementById("locust-info");
  r.episodes[r.index].info.forEach(function (line) {
    var d = document.createElement("div"); d.textContent = line; info.appendChild(d);
  });
  function show(k) { location.hash = "episode=" + k; location.reload(); }
  sel.addEventListener("change", function () { show(sel.value); });
  // the address edited or the back button: the page shows what the address names
  window.addEventListener("hashchange", function () { location.reload(); });
})();"""

PANEL_CSS = """#locust-panel { position: fixed; top: 0.75em; right: 0.75em; z-index: 10;
  max-width: 32em; padding: 0.5em 0.7em; background: rgba(255, 255, 255, 0.92);
  border: 1px solid #ccc; border-radius: 4px; font: 13px/1.35 system-ui, sans-serif;
  color: #222; }
#locust-panel select { max-width: 100%; font: inherit; margin: 0.3em 0; }
#locust-panel .title { font-weight: 600; }
#locust-info div { margin-top: 0.15em; }"""


class PageError(RuntimeError):
    """viser's standalone page is not the one this module was written for."""


def split_viewer(html: str) -> tuple[str, str]:
    """viser's standalone page -> (the viewer page without its recording, the recording)."""
    found = EMBED.search(html)
    if found is None:
        raise PageError("viser's standalone page no longer holds its recording in "
                        "window.__VISER_EMBED_DATA__: the HTML replay is written for viser 1.1")
    return html[:found.start()] + html[found.end():], found.group(1)


def _script_safe(text: str) -> str:
    """JSON inside a <script> element: no ``</`` that could close it."""
    return text.replace("</", "<\\/")


def page(viewer: str, title: str, episodes: list[dict]) -> str:
    """The whole page: ``viewer`` (:func:`split_viewer`'s first part), ``episodes`` each a dict
    of ``label`` (the chooser's line), ``info`` (lines shown for it) and ``data`` (its
    recording)."""
    data = _script_safe(json.dumps(episodes, separators=(",", ":")))
    esc = title.replace("&", "&amp;").replace("<", "&lt;")
    head = (f'<script id="locust-episodes" type="application/json">{data}</script>'
            f"<script>{PICK_JS}</script><style>{PANEL_CSS}</style>")
    panel = (f'<div id="locust-panel"><div class="title">{esc}</div>'
             f'<select id="locust-episode" aria-label="episode"></select>'
             f'<div id="locust-info"></div></div><script>{PANEL_JS}</script>')
    viewer = re.sub(r"<title>.*?</title>", lambda _: f"<title>{esc}</title>", viewer, count=1,
                    flags=re.S)
    head_end, body_end = viewer.index("</head>"), viewer.rindex("</body>")
    return viewer[:head_end] + head + viewer[head_end:body_end] + panel + viewer[body_end:]
