"""`mamp record` and `mamp view` in a real browser: headless Chromium (Debian's `chromium`, driven by Playwright)
draws strokes, saves them, trains a tiny model and shows its field; a hover draws the rollout from a point.
A hostile page on another local port, and one that rebinds its own host name to 127.0.0.1, try to overwrite
the recording, start a training and read the recorder's state: they change and read nothing.

Screenshots go to tests/artifacts/ (git-ignored): record_drawn.png, record_trained.png, record_hover.png,
view.png. `.ci/run` installs chromium; without it (or without playwright) these tests are skipped.
"""

import hashlib
import json
import shutil
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from mamp_jax.data.files import load_files
from mamp_jax.web import server as server_module
from mamp_jax.web.api import App
from mamp_jax.web.server import start_in_thread

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (.ci/run installs Debian's chromium "
                                                          "package: apt-get install chromium)")
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
# Fast to train on 2 cores (about 10 s, half of it compilation) and good enough to reach both goals: on the
# strokes drawn below, 2 000, 2 500, 3 000 and 4 000 iterations left 0 % spurious starts, while 1 500 (enough in
# earlier CI runs) left a right-hand attractor 20 px off its goal and 51 % spurious with jax 0.10.2, flax 0.12.8.
ITERATIONS = 3000
TRAIN_SET = "threshold=10 end_at_goal=true grid_steps=400 learning_rate=1e-3"
REBOUND = "rebound.test"  # a host name the browser resolves to 127.0.0.1, as a DNS-rebinding attacker's would


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM,
                                    args=["--no-sandbox", f"--host-resolver-rules=MAP {REBOUND} 127.0.0.1"])
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def recorder(tmp_path_factory):
    out = tmp_path_factory.mktemp("record") / "demos"
    app = App("record", out_dir=out)
    server, url = start_in_thread(app)
    yield app, url, out
    server.shutdown()
    server.server_close()


def _draw(page, box, points, steps=12):
    """One stroke through ``points`` (canvas pixels from the top-left), like a hand: press, drag, release."""
    x0, y0 = box["x"], box["y"]
    page.mouse.move(x0 + points[0][0], y0 + points[0][1])
    page.mouse.down()
    for x, y in points[1:]:
        page.mouse.move(x0 + x, y0 + y, steps=steps)
    page.mouse.up()


def _pen_stroke(page, box, points):
    """A stroke of a pen (Chromium's own pen input, through the DevTools protocol)."""
    cdp = page.context.new_cdp_session(page)
    x0, y0 = box["x"], box["y"]
    common = {"button": "left", "pointerType": "pen", "clickCount": 1}
    cdp.send("Input.dispatchMouseEvent", {"type": "mousePressed", "x": x0 + points[0][0], "y": y0 + points[0][1],
                                          **common})
    for x, y in points[1:]:
        cdp.send("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x0 + x, "y": y0 + y, "buttons": 1,
                                              **common})
    cdp.send("Input.dispatchMouseEvent", {"type": "mouseReleased", "x": x0 + points[-1][0],
                                          "y": y0 + points[-1][1], **common})
    cdp.detach()


def _shot(page, name) -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / name
    page.screenshot(path=str(path), full_page=True)
    return path


def test_record_train_and_hover_in_chromium(browser, recorder):
    app, url, out = recorder
    page = browser.new_page(viewport={"width": 1100, "height": 900})
    errors = []
    page.on("pageerror", lambda err: errors.append(str(err)))
    page.goto(url)
    page.wait_for_function("window.mamp.mode === 'record'")
    box = page.locator("#fg").bounding_box()
    assert (box["width"], box["height"]) == (640, 480)

    # Two demonstrations end near each goal: one goal on the left, one on the right of the canvas.
    left, right = (170, 240), (470, 240)
    for path in ([(60, 60), (120, 140), left], [(60, 420), (110, 330), (left[0] + 4, left[1] + 3)],
                 [(580, 60), (520, 150), right], [(580, 420), (530, 330), (right[0] - 3, right[1] + 4)]):
        _draw(page, box, path)
    page.mouse.click(box["x"] + 320, box["y"] + 60)  # a click is a stroke of one point: refused, with a message
    assert "Stroke 5: only 1 distinct point" in page.inner_text("#message")
    assert page.evaluate("window.mamp.strokes.length") == 4
    _pen_stroke(page, box, [(300, 400), (320, 380), (340, 350), (360, 330)])  # a pen stroke counts too ...
    assert page.evaluate("window.mamp.strokes.length") == 5 and page.evaluate("window.mamp.lastPointer") == "pen"
    page.click("#undo")  # ... and Undo takes it back
    assert page.evaluate("window.mamp.strokes.length") == 4

    page.click("#save")
    page.wait_for_function("window.mamp.saved")
    assert "Saved 4 demonstrations" in page.inner_text("#message")
    demos = load_files(str(out / "demo_*.npy"))  # what `mamp train --data files:DIR/demo_*.npy` reads
    assert len(demos) == 4 and all(d.shape[1] == 2 and len(d) > 20 for d in demos)
    np.testing.assert_allclose(demos[0][-1], [left[0], 480 - left[1]], atol=1.0)  # y up, pixels
    drawn = _shot(page, "record_drawn.png")

    page.select_option("#preset", "tiny")
    page.fill("#iterations", str(ITERATIONS))
    page.fill("#set", TRAIN_SET)
    page.click("#train")
    page.wait_for_function("window.mamp.fieldDrawn || window.mamp.status.state === 'failed'", timeout=90_000)
    assert page.evaluate("window.mamp.status.state") == "complete", page.inner_text("#message")
    states = page.evaluate("window.mamp.states")
    assert "training" in states and states[-1] == "complete"  # the progress bar moved through the run
    assert page.evaluate("document.getElementById('progress').value") == page.evaluate(
        "document.getElementById('progress').max") == ITERATIONS
    assert page.evaluate("window.mamp.streamlines") > 10
    field = page.evaluate("window.mamp.field")
    goals = np.asarray(field["goals"])
    assert goals.shape == (2, 2)
    assert np.min(np.linalg.norm(goals - [left[0], 480 - left[1]], axis=1)) < 15
    assert np.min(np.linalg.norm(goals - [right[0], 480 - right[1]], axis=1)) < 15
    assert field["grid"]["spurious_pct"] == 0.0  # every grid start reaches a goal
    trained = _shot(page, "record_trained.png")

    box = page.locator("#fg").bounding_box()  # (the same place unless a long message moved it)
    before = page.evaluate("document.getElementById('fg').toDataURL()")
    page.mouse.move(box["x"] + 300, box["y"] + 100)
    page.wait_for_function("window.mamp.trajectory !== null")
    trajectory = page.evaluate("window.mamp.trajectory")
    assert len(trajectory["path"]) > 10 and trajectory["steps"] == 400
    np.testing.assert_allclose(trajectory["start"], [300, 380], atol=1.0)
    assert page.evaluate("document.getElementById('fg').toDataURL()") != before  # the rollout is drawn
    assert "ends" in page.inner_text("#summary")
    hover = _shot(page, "record_hover.png")

    page.click("#clear")
    page.click("#train")
    assert "Nothing drawn" in page.inner_text("#message")
    page.fill("#width", "800")
    page.fill("#height", "500")
    page.click("#resize")  # the canvas size setting
    box = page.locator("#fg").bounding_box()
    assert (box["width"], box["height"]) == (800, 500)
    assert not errors, errors
    for path in (drawn, trained, hover):
        assert path.stat().st_size > 10_000, path
    page.close()


def _draw_set(page, box, strokes, height):
    """Draws hand-drawn-style ``strokes`` (``[x, y, t_ms]`` in canvas pixels, y up) point by point."""
    for stroke in strokes:
        _draw(page, box, [(x, height - y) for x, y, _ in stroke], steps=1)


@pytest.mark.parametrize("name", ["TWO_GOALS", "THREE_GOALS"])
def test_hand_drawn_sets_drawn_through_the_recorder_save_their_strokes(browser, tmp_path, name):
    import handdrawn

    from mamp_jax.data.stroke_checks import reversed_strokes

    strokes = getattr(handdrawn, name)
    app = App("record", out_dir=tmp_path / "demos")
    server, url = start_in_thread(app)
    try:
        page = browser.new_page(viewport={"width": 1000, "height": 800})
        page.goto(url)
        page.wait_for_function("window.mamp.mode === 'record'")
        width, height = handdrawn.CANVAS
        page.fill("#width", str(width))
        page.fill("#height", str(height))
        page.click("#resize")
        box = page.locator("#fg").bounding_box()
        assert (box["width"], box["height"]) == (width, height)
        _draw_set(page, box, strokes, height)
        assert page.evaluate("window.mamp.strokes.length") == len(strokes)
        page.click("#save")
        page.wait_for_function("window.mamp.saved")
        page.close()
    finally:
        server.shutdown()
        server.server_close()
    drawn = load_files(str(tmp_path / "demos" / "demo_*.npy"))
    # The files are the strokes, within the pixel the browser rounds pointer positions to, and the same as the
    # set written without a browser (tests/handdrawn.write_set, which the accuracy runs train on).
    handdrawn.write_set(tmp_path / "direct", strokes)
    direct = load_files(str(tmp_path / "direct" / "demo_*.npy"))
    assert len(drawn) == len(direct) == len(strokes)
    for got, want in zip(drawn, direct):
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, atol=1.0)
    assert reversed_strokes(drawn) == ([len(strokes) - 1] if name == "THREE_GOALS" else [])


def test_view_a_saved_run_in_chromium(browser, recorder):
    app, _, out = recorder
    run = out / "run"
    if not (run / "metrics.json").is_file():
        pytest.skip("needs the run trained by test_record_train_and_hover_in_chromium")
    viewer = App("view", run_dir=run)
    server, url = start_in_thread(viewer)
    try:
        page = browser.new_page(viewport={"width": 1000, "height": 900})
        page.goto(url)
        page.wait_for_function("window.mamp.fieldDrawn", timeout=60_000)
        assert page.evaluate("window.mamp.mode") == "view"
        assert page.evaluate("window.mamp.streamlines") > 10
        assert page.is_hidden("#train") and page.is_hidden("#save")
        assert len(page.evaluate("window.mamp.field.demos")) == 4
        shot = _shot(page, "view.png")
        assert shot.stat().st_size > 10_000
        page.close()
    finally:
        server.shutdown()
        server.server_close()


# -- hostile pages -------------------------------------------------------------------------------------------

# What another web page can send without the token: "simple" requests (text/plain, no custom header) need no
# CORS preflight, so the browser sends them and only hides the answer; the rest it sends only if the server
# allows them in a preflight. attack() resolves to each request's outcome once all have settled.
HOSTILE_PAGE = """<!DOCTYPE html><title>hostile</title><script>
const target = TARGET;
const line = Array.from({length: 12}, (_, k) => [10 + 20 * k, 10 + 10 * k, 16 * k]);
const junk = JSON.stringify({strokes: [line], canvas: {width: 640, height: 480}});
const train = JSON.stringify({method: "multi_condor", goals: 1, preset: "tiny", iterations: 10});
async function attempt(results, name, path, options) {
  try {
    const r = await fetch(target + path, options);
    results[name] = r.type === "opaque" ? "opaque" : r.status + " " + await r.text();
  } catch (err) { results[name] = "failed: " + err.message; }
}
async function attack() {
  const results = {};
  try {
    const plain = body => ({method: "POST", mode: "no-cors", headers: {"Content-Type": "text/plain"}, body});
    await attempt(results, "demos", "api/demos", plain(junk));
    await attempt(results, "train", "api/train", plain(train));
    await attempt(results, "info", "api/info", {});
    await attempt(results, "page", "", {});
    await attempt(results, "json_demos", "api/demos", {method: "POST", body: junk,
                                                       headers: {"Content-Type": "application/json"}});
    await attempt(results, "guessed_token", "api/train", {method: "POST", body: train,
      headers: {"Content-Type": "application/json", "X-Mamp-Token": "guess"}});
    await new Promise(done => { const img = new Image(); img.onload = img.onerror = done;
                                img.src = target + "api/field?box=0,0,10,10"; });
  } finally { document.title = "done"; }
  return results;
}
</script>"""


def _hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def victim(tmp_path, monkeypatch):
    """A recorder with four saved demonstrations and a run folder, and the tokens its server was sent."""
    out = tmp_path / "victim"
    app = App("record", out_dir=out)
    strokes = [[[x, y + 10 * k, 16 * k] for k, (x, y) in enumerate([(60, 60), (120, 140), (170 + i, 240)])]
               for i in range(4)]
    assert app.post("/api/demos", json.dumps({"strokes": strokes, "canvas": {"width": 640, "height": 480}})
                    .encode())[0] == 200
    (out / "run").mkdir()
    (out / "run" / "config.json").write_text(json.dumps({"status": "complete", "config": {}}))
    (out / "run" / "params.msgpack").write_bytes(b"the trained model")
    checked = []
    real_check = server_module.check_token
    monkeypatch.setattr(server_module, "check_token", lambda given, token: checked.append(given)
                        or real_check(given, token))
    return App("record", out_dir=out), out, checked


def _serve_hostile(html: str) -> ThreadingHTTPServer:
    class Hostile(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            body = html.encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    hostile = ThreadingHTTPServer(("127.0.0.1", 0), Hostile)
    threading.Thread(target=hostile.serve_forever, daemon=True).start()
    return hostile


def _stop(server) -> None:
    server.shutdown()
    server.server_close()


def test_a_page_on_another_port_changes_and_reads_nothing(browser, victim):
    app, out, checked = victim
    before, status = _hashes(out), app.get_status()
    assert status["state"] == "complete" and len(before) == 7  # 4 demos, recording.json, 2 run files
    server, _ = start_in_thread(app)
    target = f"http://127.0.0.1:{server.server_port}/"
    hostile = _serve_hostile(HOSTILE_PAGE.replace("TARGET", json.dumps(target)))
    try:
        page = browser.new_page()
        page.goto(f"http://127.0.0.1:{hostile.server_port}/")
        results = page.evaluate("attack()")
        assert page.title() == "done"
        page.close()
    finally:
        _stop(hostile)
        _stop(server)
    assert results["demos"] == results["train"] == "opaque"  # sent, the answer hidden from the page ...
    assert checked.count(None) >= 4  # ... and refused for want of the token: demos, train, info, the image
    for name in ("info", "page", "json_demos", "guessed_token"):  # not readable, or not sent at all
        assert results[name].startswith("failed: "), (name, results[name])
    assert _hashes(out) == before
    assert app.get_status() == status


def test_a_rebinding_page_reads_nothing(browser, victim):
    """DNS rebinding: the attacker's page comes from its server at REBOUND:PORT; then its name resolves to
    127.0.0.1 where the recorder listens on that same PORT, so the page's requests are same-origin and reach
    the recorder, with REBOUND in their Host header."""
    app, out, _ = victim
    before, status = _hashes(out), app.get_status()
    hostile = _serve_hostile(HOSTILE_PAGE.replace("TARGET", 'location.origin + "/"'))
    port = hostile.server_port
    page = browser.new_page()
    page.goto(f"http://{REBOUND}:{port}/")
    _stop(hostile)  # the name now leads to the recorder
    server, _ = start_in_thread(app, port)
    try:
        results = page.evaluate("attack()")
        page.close()
    finally:
        _stop(server)
    for name in ("demos", "train", "info", "page", "json_demos", "guessed_token"):  # same-origin: answers read
        assert results[name].startswith("421 "), (name, results[name])
        assert f"Host '{REBOUND}:{port}': this server answers only to 127.0.0.1" in results[name]
    assert str(out) not in json.dumps(results)
    assert _hashes(out) == before
    assert app.get_status() == status
