"""The replay of a real episode in headless Chromium: it renders, and the time slider's frames play.

Two looks at the file: a screenshot of the untouched file (the WebGL scene is drawn: seafloor
and target colours on screen), and the DOM of a copy with a small probe script that records
every page error and animates to the last frame, as the slider does.
"""

import html as htmllib
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from matplotlib.image import imread

from samarl.viz.replay import TARGET_COLORS, replay_figure, write_replay

CHROMIUM = shutil.which("chromium")
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        CHROMIUM is None, reason="headless Chromium not installed (Debian: apt-get install -y chromium)"
    ),
]

# Runs without a user profile, a GPU, or the network (root needs --no-sandbox); WebGL falls back
# to SwiftShader, which newer Chromium only allows when asked.
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1200,800",
    "--virtual-time-budget=8000",
]

# Injected at the top of <head>: collects uncaught errors, rejected promises and console.error.
PROBE_HEAD = """<script>
window.__probeErrors = [];
window.addEventListener("error", function (e) { __probeErrors.push("error: " + e.message); });
window.addEventListener("unhandledrejection", function (e) { __probeErrors.push("rejection: " + e.reason); });
(function () { var ce = console.error; console.error = function () {
  __probeErrors.push("console.error: " + Array.prototype.join.call(arguments, " ")); ce.apply(console, arguments); }; })();
</script>"""

# Appended at the end of <body>: waits for the frames, animates to frame `LAST` like a slider
# click, then writes what it saw into <pre id="probe">.
PROBE_TAIL = """<script>
(function () {
  var tries = 0;
  function report(extra) {
    var pre = document.createElement("pre"); pre.id = "probe";
    pre.textContent = JSON.stringify(Object.assign({errors: __probeErrors}, extra));
    document.body.appendChild(pre);
  }
  function poll() {
    var gd = document.querySelector(".js-plotly-plot");
    var frames = gd && gd._transitionData ? gd._transitionData._frames : [];
    if (!frames || !frames.length) { return ++tries < 100 ? setTimeout(poll, 50) : report({frames: 0}); }
    Plotly.animate(gd, ["LAST"], {mode: "immediate", frame: {duration: 0, redraw: true}, transition: {duration: 0}})
      .then(function () {
        report({frames: frames.length, data: gd.data.map(function (d) { return {name: d.name, x: d.x}; })});
      }, function (e) { __probeErrors.push("animate: " + e); report({frames: frames.length}); });
  }
  window.addEventListener("load", poll);
})();
</script>"""


def _chromium(tmp_path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / "profile"
    return subprocess.run(
        [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True, timeout=180
    )


def _probe(tmp_path, html: str, last: str) -> tuple[dict, str]:
    """Open `html` with the probe; returns (the probe's report, the rendered DOM without scripts)."""
    page = tmp_path / "probed.html"
    page.write_text(
        html.replace("<head>", "<head>" + PROBE_HEAD, 1).replace(
            "</body>", PROBE_TAIL.replace("LAST", last) + "</body>", 1
        )
    )
    dom = _chromium(tmp_path, "--dump-dom", page.as_uri()).stdout
    # The plotly bundle inside <script> names every class it creates; only the rendered elements count.
    dom = re.sub(r"<script\b.*?</script>", "", dom, flags=re.DOTALL)
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, flags=re.DOTALL)
    assert found, "the probe never reported: the page did not finish loading"
    return json.loads(htmllib.unescape(found.group(1))), dom


@pytest.fixture(scope="module")
def replay(tmp_path_factory, episode_scene):
    path = tmp_path_factory.mktemp("replay") / "replay.html"
    write_replay(episode_scene, str(path))
    return path


def test_probe_reports_a_page_error(tmp_path):
    # The error check below is only worth something if the probe sees errors at all.
    html = "<html><head></head><body><script>null.boom();</script></body></html>"
    report, _ = _probe(tmp_path, html, last="0")
    assert report["frames"] == 0
    assert any("boom" in e or "null" in e for e in report["errors"]), report["errors"]


def test_replay_draws_the_scene_on_screen(tmp_path, replay, episode_scene):
    shot = tmp_path / "replay.png"
    run = _chromium(tmp_path, "--enable-logging=stderr", "--v=0", f"--screenshot={shot}", replay.as_uri())
    assert "Uncaught" not in run.stderr, run.stderr
    rgb = (imread(shot)[..., :3] * 255).astype(np.int16)  # [H, W, 3]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    # The seafloor surface is the only large sandy-brown area (about 8 % of the screen); without
    # WebGL there is none, only plotly's "WebGL is not supported" notice.
    sandy = (r > g) & (g > b) & (r - b > 35)
    assert sandy.mean() > 0.03, f"seafloor covers {sandy.mean():.1%} of the screenshot"
    # Each target (diamond, desired ring, its AUVs and trails) in its colour, right of the legend.
    scene_part = rgb[:, int(0.25 * rgb.shape[1]) :]
    for j in range(episode_scene.target_pos.shape[1]):
        want = np.array([int(TARGET_COLORS[j][k : k + 2], 16) for k in (1, 3, 5)])
        assert (np.abs(scene_part - want).max(-1) < 25).sum() > 30, f"no target-{j + 1} colour in the scene"


def test_replay_plays_its_last_frame_without_errors(tmp_path, replay, episode_scene):
    fig = replay_figure(episode_scene)
    first, last = fig["frames"][0], fig["frames"][-1]
    want = next(d for d in last["data"] if d["name"] == "target 1")["x"]
    assert want != next(d for d in first["data"] if d["name"] == "target 1")["x"]  # else nothing to see move
    report, dom = _probe(tmp_path, replay.read_text(), last=last["name"])
    assert report["errors"] == []
    assert report["frames"] == len(fig["frames"])
    shown = next(d for d in report["data"] if d["name"] == "target 1")["x"]
    assert shown == pytest.approx(want)
    assert 'class="plot-container plotly"' in dom
    assert re.search(r'<div class="gl-container">.*?<canvas', dom, flags=re.DOTALL), "no WebGL canvas"
    assert 'class="slider-container"' in dom
    legend = re.findall(r'class="legendtext"[^>]*>([^<]+)<', dom)
    for name in ("seafloor", "cluster head (LC-AUV)", "follower", "target 1", "target 2"):
        assert name in legend, (name, legend)
