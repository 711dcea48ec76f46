"""`mamp record` / `mamp view` without a browser: stroke validation, saving through the project's loader, the
training endpoint, the viewer of a saved run, the HTTP server and its port, the CLI errors."""

import json
import socket
import urllib.error
import urllib.request

import numpy as np
import pytest
from strokes import CANVAS, FOUR, TRAIN

from mamp_jax.cli import main
from mamp_jax.data import load_spec
from mamp_jax.data.files import load_files
from mamp_jax.web.api import App
from mamp_jax.web.demos import clean_stroke, clean_strokes, demo_spec, load_recording
from mamp_jax.web.server import page_html, start_in_thread


def _post(app, path, payload):
    return app.post(path, json.dumps(payload).encode())


def test_clean_stroke_drops_repeated_points_and_keeps_time_from_the_start():
    raw = [[10, 20, 500], [10, 20, 516], [11, 20, 532], [11, 20, 548], [12, 21, 564]]
    stroke = clean_stroke(raw, 0)
    np.testing.assert_array_equal(stroke.points, [[10, 20], [11, 20], [12, 21]])
    np.testing.assert_array_equal(stroke.t_ms, [0, 32, 64])


@pytest.mark.parametrize("raw, message", [
    ([[5, 5, 0]], "stroke 3 (demo_002.npy): only 1 distinct point (1 recorded)"),
    ([[5, 5, 0], [5, 5, 16], [5, 5, 32]], "stroke 3 (demo_002.npy): only 1 distinct point (3 recorded)"),
    ([], "stroke 3 (demo_002.npy): only 0 distinct points"),
    ([[5, 5, 0], [6, float("nan"), 16]], "stroke 3 (demo_002.npy): point 1 is [6, nan, 16], expected [x, y, t_ms]"),
    ([[5, 5], [6, 6]], "point 0 is [5, 5], expected [x, y, t_ms] (three finite numbers)"),
    ([[5, 5, 0], [6, "a", 16]], "point 1 is [6, 'a', 16]"),
    ([[5, 5, 100], [6, 6, 50]], "stroke 3 (demo_002.npy): the timestamps go backwards after point 0"),
    ("abc", "stroke 3 (demo_002.npy): expected a list of [x, y, t_ms] points, got str"),
])
def test_bad_strokes_are_rejected_naming_the_stroke(raw, message):
    with pytest.raises(ValueError) as err:
        clean_strokes([FOUR[0], FOUR[1], raw])
    assert message in str(err.value)


def test_nothing_drawn_is_a_clear_message(tmp_path):
    app = App("record", out_dir=tmp_path / "rec")
    status, answer = _post(app, "/api/demos", {"strokes": [], "canvas": CANVAS})
    assert status == 400 and answer["error"].startswith("nothing drawn")
    status, answer = _post(app, "/api/train", TRAIN)
    assert status == 400 and answer["error"].startswith("nothing drawn")
    assert not (tmp_path / "rec").exists()  # nothing written


def test_saved_demos_load_through_the_project_loader(tmp_path):
    out = tmp_path / "rec"
    app = App("record", out_dir=out)
    strokes = FOUR + [[[1, 2, 0], [1, 2, 8], [3, 4, 16]]]  # the repeated point is dropped
    status, answer = _post(app, "/api/demos", {"strokes": strokes, "canvas": CANVAS})
    assert status == 200, answer
    assert answer["files"] == [f"demo_{i:03d}.npy" for i in range(5)] and answer["repeats_dropped"] == 1
    assert answer["data"] == demo_spec(out) == f"files:{out.resolve()}/demo_*.npy"
    for demos in (load_files(str(out / "demo_*.npy")), load_files(str(out)), load_spec(answer["data"])[0]):
        assert len(demos) == 5
        for demo, stroke in zip(demos[:4], FOUR):
            np.testing.assert_array_equal(demo, np.asarray(stroke)[:, :2])  # (T, 2) pixels, y up, as drawn
        np.testing.assert_array_equal(demos[4], [[1, 2], [3, 4]])
    index = json.loads((out / "recording.json").read_text())
    assert index["canvas"] == CANVAS and "y up" in index["units"]
    assert index["demos"][0]["t_ms"][:3] == [0, 16, 32] and index["demos"][4]["t_ms"] == [0, 16]
    assert not list(out.glob(".*"))  # no temporary files left

    # Saving fewer strokes leaves exactly those; a new App goes on with the saved recording.
    assert _post(app, "/api/demos", {"strokes": FOUR[:2], "canvas": {"width": 800, "height": 600}})[0] == 200
    assert sorted(p.name for p in out.glob("*.npy")) == ["demo_000.npy", "demo_001.npy"]
    assert len(load_files(str(out))) == 2
    again = App("record", out_dir=out)
    assert again.canvas == (800, 600)
    assert again.info()["strokes"] == [[[p[0], p[1], p[2] - 1000.0] for p in s] for s in FOUR[:2]]
    strokes, canvas = load_recording(out)
    assert len(strokes) == 2 and canvas == (800, 600)


def test_save_rejects_a_bad_stroke_and_a_bad_canvas(tmp_path):
    app = App("record", out_dir=tmp_path / "rec")
    status, answer = _post(app, "/api/demos", {"strokes": FOUR[:1] + [[[3, 3, 0]]], "canvas": CANVAS})
    assert status == 400 and answer["error"].startswith("stroke 2 (demo_001.npy): only 1 distinct point")
    status, answer = _post(app, "/api/demos", {"strokes": FOUR, "canvas": {"width": 20, "height": 480}})
    assert status == 400 and "canvas width 20" in answer["error"]
    assert not (tmp_path / "rec").exists()


@pytest.mark.parametrize("change, message", [
    ({"goals": 5}, "5 goals but only 4 demonstrations: draw at least one demonstration per goal"),
    ({"method": "nope"}, "method 'nope': expected one of"),
    ({"preset": "huge"}, "preset 'huge': expected one of"),
    ({"goals": 0}, "goals 0: must be a whole number in [1, 20]"),
    ({"goals": 21}, "goals 21: must be a whole number in [1, 20]"),
    ({"iterations": -3}, "iterations -3: must be a whole number in [1, 200000]"),
    ({"iterations": 10**12}, "iterations 1000000000000: must be a whole number in [1, 200000]"),
    ({"iterations": None, "set": "iterations=300000"},
     "iterations=300000: must be in [1, 200000] for a training started from the page"),
    ({"set": "grid=1000"}, "grid=1000: must be in [1, 300]"),
    ({"set": "grid_steps=10000000"}, "grid_steps=10000000: must be in [0, 20000]"),
    ({"set": "batch_size=4096 window=30 hidden=1024 n_layers=8"},
     "batch_size x window x max(hidden, latent_dim) x n_layers = 1006632960: at most 268435456"),
    ({"set": "lerning_rate=1"}, "did you mean 'learning_rate'?"),
    ({"set": "window=40"}, "stroke 1 (demo_000.npy) has 30 points, fewer than the training window (window=40)"),
    ({"method": "condor"}, "method 'condor' with latent_dynamics='single' has a single attractor"),
])
def test_train_requests_are_checked_before_training(tmp_path, change, message):
    app = App("record", out_dir=tmp_path / "rec")
    assert _post(app, "/api/demos", {"strokes": FOUR, "canvas": CANVAS})[0] == 200
    status, answer = _post(app, "/api/train", {**TRAIN, **change})
    assert status == 400 and message in answer["error"], answer
    assert app.get_status()["state"] == "idle" and not (tmp_path / "rec" / "run").exists()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A recorder that has trained a tiny model on FOUR (goals near (170, 240) and (470, 240))."""
    out = tmp_path_factory.mktemp("web") / "rec"
    app = App("record", out_dir=out)
    assert _post(app, "/api/demos", {"strokes": FOUR, "canvas": CANVAS})[0] == 200
    status, answer = _post(app, "/api/train", TRAIN)
    assert status == 200 and answer["state"] == "training" and answer["total"] == 200
    assert _post(app, "/api/train", TRAIN)[0] == 409  # one training at a time
    assert _post(app, "/api/demos", {"strokes": FOUR, "canvas": CANVAS})[0] == 409
    final = app.wait(120)
    assert final["state"] == "complete", final
    return app, out


def test_training_reports_progress_and_writes_a_run(trained):
    app, out = trained
    status = app.get_status()
    assert status["done"] == status["total"] == 200
    assert status["command"].startswith(f"mamp train --method multi_condor --data 'files:{out.resolve()}/demo_*.npy' "
                                         "--preset tiny --goals 2 --iterations 200 --out ")
    meta = json.loads((out / "run" / "config.json").read_text())
    assert meta["status"] == "complete" and meta["data"] == demo_spec(out)
    assert meta["config"]["n_goals"] == 2 and meta["config"]["iterations"] == 200
    assert (out / "run" / "plots" / "vector_field.png").is_file()


def test_field_and_trajectory_of_the_trained_recording(trained):
    app, _ = trained
    status, field = app.get("/api/field", {"box": "0,0,640,480"})
    assert status == 200, field
    assert field["box"] == [0, 0, 640, 480] and len(field["xs"]) == len(field["ys"]) == 40
    assert np.asarray(field["u"]).shape == np.asarray(field["v"]).shape == (40, 40)
    goals = np.asarray(field["goals"])
    for target in ((170, 240), (470, 240)):  # k-means of the end points, in pixels
        assert np.min(np.linalg.norm(goals - target, axis=1)) < 5
    grid = field["grid"]
    assert len(grid["starts"]) == len(grid["ends"]) == len(grid["goal"]) == len(grid["spurious"]) == 100
    status, path = _post(app, "/api/trajectory", {"x": 300, "y": 400})
    assert status == 200 and path["steps"] == 200 and path["start"] == [300, 400]
    assert path["path"][0] == pytest.approx([300, 400], abs=1e-3) and path["path"][-1] == path["end"]
    assert path["goal"] in (0, 1) and path["distance"] == pytest.approx(
        np.linalg.norm(goals[path["goal"]] - path["end"]), rel=1e-5)
    assert _post(app, "/api/trajectory", {"x": "a", "y": 1}) == (400, {"error": "x 'a': expected a finite number"})
    assert app.get("/api/field", {"box": "1,2,3"})[0] == 400


def test_view_of_a_saved_run_matches_its_metrics(trained):
    _, out = trained
    viewer = App("view", run_dir=out / "run")
    field = viewer.field({})  # the workspace box: the grid of `mamp train`'s evaluation
    metrics = json.loads((out / "run" / "metrics.json").read_text())
    assert field["grid"]["spurious_pct"] == pytest.approx(metrics["spurious_pct"]["per_seed"][0], abs=1e-3)
    # Still-moving and edge starts as the evaluation counts them, and only among the spurious ones.
    g = field["grid"]
    assert g["still_moving_pct"] == pytest.approx(metrics["spurious_moving_pct"]["per_seed"][0], abs=1e-3)
    assert g["at_edge_pct"] == pytest.approx(metrics["spurious_edge_pct"]["per_seed"][0], abs=1e-3)
    spurious = np.asarray(g["spurious"])
    assert not np.any(np.asarray(g["still_moving"]) & ~spurious) and not np.any(np.asarray(g["at_edge"]) & ~spurious)
    assert field["metrics"]["rmse"] == pytest.approx(metrics["rmse"]["per_seed"][0])
    assert len(field["demos"]) == 4 and field["run"]["method"] == "multi_condor"
    for path, payload in (("/api/demos", {"strokes": FOUR}), ("/api/train", TRAIN)):
        status, answer = _post(viewer, path, payload)
        assert status == 403 and answer["error"].startswith("viewer mode")


def _api_request(url, path, data=None):
    """A request of the page to ``path``: the server's address without the token query, the token as a header."""
    base, token = url.split("?token=")
    headers = {"X-Mamp-Token": token}
    if data is not None:
        headers["Content-Type"] = "application/json"
    return urllib.request.Request(base + path.lstrip("/"), data=data, headers=headers,
                                  method="GET" if data is None else "POST")


def test_http_server_serves_the_page_and_the_api(trained):
    _, out = trained
    server, url = start_in_thread(App("view", run_dir=out / "run"))
    try:
        assert url.startswith(f"http://127.0.0.1:{server.server_port}/?token=")
        with urllib.request.urlopen(url) as response:
            page = response.read()
        assert page == page_html() and b"<canvas" in page
        assert b"http://" not in page and b"https://" not in page  # nothing fetched from the internet
        with urllib.request.urlopen(_api_request(url, "api/info")) as response:
            assert json.loads(response.read())["mode"] == "view"
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(_api_request(url, "api/trajectory", b"{not json"))
        assert err.value.code == 400 and "not valid JSON" in json.loads(err.value.read())["error"]
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(_api_request(url, "api/nope"))
        assert err.value.code == 404
    finally:
        server.shutdown()
        server.server_close()


def test_field_before_training_is_a_clear_message(tmp_path):
    status, answer = App("record", out_dir=tmp_path).get("/api/field", {})
    assert status == 404 and answer["error"].startswith("no trained model yet")


def test_port_in_use_is_a_cli_error(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code = main(["record", "--out", str(tmp_path / "rec"), "--port", str(port), "--no-browser"])
    assert code == 2
    err = capsys.readouterr().err
    assert f"mamp record: error: --port {port}: 127.0.0.1:{port} is already in use" in err


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "missing", "no such folder"),
    (lambda p: p, "no config.json (is this a folder written by 'mamp train'?)"),
])
def test_view_of_a_bad_run_folder_is_a_cli_error(tmp_path, capsys, make, message):
    run = make(tmp_path)
    assert main(["view", "--run", str(run), "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mamp view: error: run {run}") and message in err


def test_bad_canvas_option_is_a_cli_error(tmp_path, capsys):
    assert main(["record", "--out", str(tmp_path), "--canvas", "big", "--no-browser"]) == 2
    assert "--canvas 'big': expected WIDTHxHEIGHT" in capsys.readouterr().err


def test_mamp_view_serves_until_ctrl_c(trained):
    import signal
    import subprocess
    import sys

    _, out = trained
    # A pytest-xdist worker ignores SIGINT, and an ignored signal stays ignored in its children: give the
    # child the default a shell gives, so that its Python turns Ctrl-C into KeyboardInterrupt.
    process = subprocess.Popen([sys.executable, "-m", "mamp_jax.cli", "view", "--run", str(out / "run"), "--port", "0",
                                "--no-browser"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = process.stdout.readline()  # printed once the server listens
        assert line.startswith(f"mamp view: viewing {out / 'run'}; open http://127.0.0.1:"), line
        url = line.split("open ")[1].split()[0]
        with urllib.request.urlopen(_api_request(url, "api/info"), timeout=30) as response:
            assert json.loads(response.read())["run_dir"] == str(out / "run")
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=60) == 0
        assert "mamp view: stopped" in process.stderr.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
