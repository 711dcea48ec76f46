"""`mamp record` / `mamp view` against requests that are not its page's: the token, Host, Origin, Content-Type,
Content-Length and nesting checks of the server, its 500 answer, the training limits, the backups of
recordings and runs, the bounded field cache and the rate limit of new field boxes. Raw HTTP over a socket,
so that every header is the test's own."""

import hashlib
import json
import re
import socket
from pathlib import Path

import pytest
from strokes import CANVAS, FOUR, TRAIN

from mamp_jax.data import load_spec
from mamp_jax.data.files import load_files
from mamp_jax.web import api as api_module
from mamp_jax.web.api import TRAIN_LIMITS, App, TokenBucket
from mamp_jax.web.demos import demo_spec
from mamp_jax.web.server import MAX_BODY, local_hosts, nested_deeper_than, start_in_thread
from mamp_jax.web.view import FIELD_CACHE_SIZE, LruCache

DEMOS = json.dumps({"strokes": FOUR, "canvas": CANVAS}).encode()
JUNK = json.dumps({"strokes": [[[1, 1, 0], [2, 2, 16]]], "canvas": CANVAS}).encode()


def _hashes(root: Path) -> dict[str, str]:
    """Every file under ``root``: relative path -> sha256."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


class Server:
    """An App served in a thread, and raw HTTP/1.1 exchanges with it."""

    def __init__(self, app: App):
        self.app = app
        self.http, self.url = start_in_thread(app)
        self.port = self.http.server_port
        self.token = self.url.split("?token=")[1]

    def close(self):
        self.http.shutdown()
        self.http.server_close()

    def exchange(self, method, path, headers=None, body=b"", host=None):
        """``(status, headers, body)`` of one request carrying exactly ``headers`` (plus Host and
        Connection: close); a JSON answer's body is decoded."""
        host = f"127.0.0.1:{self.port}" if host is None else host
        lines = [f"{method} {path} HTTP/1.1", f"Host: {host}", "Connection: close"]
        lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
        with socket.create_connection(("127.0.0.1", self.port), timeout=60) as sock:
            sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode() + body)
            chunks = []
            while chunk := sock.recv(1 << 16):
                chunks.append(chunk)
        head, _, payload = b"".join(chunks).partition(b"\r\n\r\n")
        status_line, *header_lines = head.decode("latin-1").split("\r\n")
        answer_headers = {k.strip().lower(): v.strip() for k, v in (line.split(":", 1) for line in header_lines)}
        if answer_headers.get("content-type") == "application/json":
            payload = json.loads(payload)
        return int(status_line.split()[1]), answer_headers, payload

    def get(self, path, token=True, **kw):
        headers = {"X-Mamp-Token": self.token} if token is True else ({"X-Mamp-Token": token} if token else {})
        return self.exchange("GET", path, {**headers, **kw.pop("headers", {})}, **kw)

    def post(self, path, body, token=True, content_type="application/json", headers=None, **kw):
        all_headers = {"Content-Length": str(len(body))}
        if content_type is not None:
            all_headers["Content-Type"] = content_type
        if token:
            all_headers["X-Mamp-Token"] = self.token if token is True else token
        return self.exchange("POST", path, {**all_headers, **(headers or {})}, body, **kw)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A recorder served over HTTP with FOUR saved and a tiny model trained into DIR/run."""
    out = tmp_path_factory.mktemp("web_security") / "rec"
    app = App("record", out_dir=out)
    assert app.post("/api/demos", DEMOS)[0] == 200
    assert app.post("/api/train", json.dumps(TRAIN).encode())[0] == 200
    assert app.wait(180)["state"] == "complete"
    server = Server(app)
    yield server, out
    server.close()


@pytest.fixture
def recorder(tmp_path):
    """A recorder of an empty folder, served over HTTP."""
    server = Server(App("record", out_dir=tmp_path / "rec"))
    yield server, tmp_path / "rec"
    server.close()


def _snapshot(server, out) -> tuple[dict, dict]:
    """What a refused request must leave as it was: every file under ``out`` and the app's status."""
    return _hashes(out), server.app.get_status()


# -- the token ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("token", [None, "wrong", "x" * 43])
def test_api_without_the_token_is_refused_and_changes_nothing(trained, token):
    server, out = trained
    before = _snapshot(server, out)
    for path in ("/api/info", "/api/status", "/api/field?box=0,0,10,10"):
        status, _, answer = server.get(path, token=token)
        assert status == 403, (path, answer)
        assert answer["error"].startswith(f"{'missing' if token is None else 'wrong'} X-Mamp-Token header")
        assert str(out) not in json.dumps(answer)
    for path, body in (("/api/demos", JUNK), ("/api/train", json.dumps({**TRAIN, "iterations": 10}).encode())):
        status, _, answer = server.post(path, body, token=token)
        assert status == 403 and "X-Mamp-Token" in answer["error"]
    assert _snapshot(server, out) == before
    assert server.get("/api/status")[0] == 200  # and the page's own requests still pass


def test_the_page_is_served_only_with_its_token(trained):
    server, _ = trained
    for path in ("/", "/index.html", "/?token=wrong", f"/?token={server.token[:-1]}"):
        status, headers, text = server.exchange("GET", path)
        assert status == 403 and headers["content-type"].startswith("text/plain"), path
        assert b"open the address that 'mamp record' or 'mamp view' printed" in text
        assert b"<script" not in text
    status, headers, page = server.exchange("GET", f"/?token={server.token}")
    assert status == 200 and b"X-Mamp-Token" in page and headers["referrer-policy"] == "no-referrer"


def test_each_server_has_its_own_token(trained):
    server, out = trained
    other = Server(App("view", run_dir=out / "run"))
    try:
        assert other.token != server.token and len(other.token) >= 40
        assert other.get("/api/info", token=server.token)[0] == 403
        assert other.get("/api/info")[0] == 200
    finally:
        other.close()


# -- Host and Origin ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("host", ["evil.example:{port}", "evil.example", "127.0.0.1:1", "127.0.0.1", "",
                                  "localhost.evil.example:{port}", "[::1]:{port}"])
def test_a_foreign_host_name_is_refused(trained, host):
    """A DNS-rebinding page reaches 127.0.0.1:PORT under its own name: it must read nothing."""
    server, out = trained
    host = host.format(port=server.port)
    for path in ("/api/info", f"/?token={server.token}"):
        status, _, answer = server.get(path, host=host)
        assert status == 421, (host, path)
        assert "this server answers only to 127.0.0.1" in answer["error"] and str(out) not in json.dumps(answer)
    before = _snapshot(server, out)
    assert server.post("/api/demos", JUNK, host=host)[0] == 421
    assert _snapshot(server, out) == before


def test_the_local_host_names_are_served(trained):
    server, out = trained
    for host in (f"127.0.0.1:{server.port}", f"localhost:{server.port}", f"LocalHost:{server.port}"):
        status, _, info = server.get("/api/info", host=host)
        assert status == 200 and info["out_dir"] == str(out)
    assert local_hosts(80) == {"127.0.0.1:80", "localhost:80", "127.0.0.1", "localhost"}


@pytest.mark.parametrize("headers", [
    {"Origin": "http://127.0.0.1:1"}, {"Origin": "http://evil.example"}, {"Origin": "null"},
    {"Origin": "https://127.0.0.1:{port}"}, {"Sec-Fetch-Site": "cross-site"}, {"Sec-Fetch-Site": "same-site"},
    {"Origin": "http://127.0.0.1:{port}", "Sec-Fetch-Site": "same-site"},
])
def test_a_post_from_another_origin_is_refused(trained, headers):
    server, out = trained
    headers = {k: v.format(port=server.port) for k, v in headers.items()}
    before = _snapshot(server, out)
    for path, body in (("/api/demos", JUNK), ("/api/train", json.dumps(TRAIN).encode())):
        status, _, answer = server.post(path, body, headers=headers)
        assert status == 403 and "only this server's own page may send this request" in answer["error"]
    assert _snapshot(server, out) == before


def test_a_post_of_the_own_page_passes(trained):
    server, _ = trained
    for headers in ({"Origin": f"http://127.0.0.1:{server.port}", "Sec-Fetch-Site": "same-origin"},
                    {"Origin": f"http://localhost:{server.port}"}, {"Sec-Fetch-Site": "none"}, {}):
        status, _, answer = server.post("/api/trajectory", b'{"x": 300, "y": 400}', headers=headers)
        assert status == 200 and answer["start"] == [300, 400]


# -- Content-Type, Content-Length, nesting ------------------------------------------------------------------

@pytest.mark.parametrize("content_type", ["text/plain", "text/plain;charset=UTF-8", None,
                                          "application/x-www-form-urlencoded", "multipart/form-data",
                                          "application/jsonp"])
def test_a_post_that_is_not_json_is_refused(trained, content_type):
    """A text/plain (or form) POST needs no CORS preflight: it must never reach the app."""
    server, out = trained
    before = _snapshot(server, out)
    status, _, answer = server.post("/api/demos", JUNK, content_type=content_type)
    assert status == 415 and answer["error"] == f"Content-Type {content_type!r}: expected application/json"
    assert _snapshot(server, out) == before


def test_json_with_a_charset_is_json(trained):
    server, _ = trained
    status, _, answer = server.post("/api/trajectory", b'{"x": 1, "y": 2}',
                                    content_type="Application/JSON; charset=utf-8")
    assert status == 200 and answer["start"] == [1, 2]


@pytest.mark.parametrize("length_headers, status, message", [
    ({"Content-Length": "-1"}, 400, "Content-Length '-1': expected a whole number of bytes >= 0"),
    ({"Content-Length": "abc"}, 400, "Content-Length 'abc': expected a whole number of bytes >= 0"),
    ({"Content-Length": "1e3"}, 400, "Content-Length '1e3': expected a whole number"),
    ({}, 411, "no Content-Length: a request body needs one"),
    ({"Transfer-Encoding": "chunked"}, 411, "Transfer-Encoding 'chunked': not accepted"),
    ({"Content-Length": str(MAX_BODY + 1)}, 413, f"request of {MAX_BODY + 1} bytes, at most {MAX_BODY}"),
])
def test_a_bad_content_length_is_refused_and_the_server_goes_on(trained, length_headers, status, message):
    server, out = trained
    before = _snapshot(server, out)
    headers = {"Content-Type": "application/json", "X-Mamp-Token": server.token, **length_headers}
    code, answer_headers, answer = server.exchange("POST", "/api/demos", headers)  # no body follows
    assert code == status and answer["error"].startswith(message), answer
    assert answer_headers["connection"] == "close"
    assert server.get("/api/status")[0] == 200
    assert _snapshot(server, out) == before


def test_a_short_body_is_refused(trained):
    server, _ = trained
    headers = {"Content-Type": "application/json", "X-Mamp-Token": server.token, "Content-Length": "100"}
    with socket.create_connection(("127.0.0.1", server.port), timeout=60) as sock:
        request = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        sock.sendall(f"POST /api/trajectory HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n{request}\r\n{{}}".encode())
        sock.shutdown(socket.SHUT_WR)
        answer = b"".join(iter(lambda: sock.recv(1 << 16), b""))
    assert answer.startswith(b"HTTP/1.0 400") or answer.startswith(b"HTTP/1.1 400")
    assert b"request body: 2 of its 100 bytes arrived" in answer


@pytest.mark.parametrize("depth", [65, 1000, 200_000])
def test_deeply_nested_json_is_refused(trained, depth):
    server, out = trained
    before = _snapshot(server, out)
    for body in ("[" * depth + "]" * depth, '{"a":' * depth + "1" + "}" * depth, "[" * depth):
        status, _, answer = server.post("/api/demos", body.encode())
        assert status == 400 and answer["error"] == "request body: JSON nested deeper than 64 levels"
    assert _snapshot(server, out) == before
    assert server.get("/api/status")[0] == 200


def test_nesting_is_counted_outside_strings():
    assert not nested_deeper_than(b'{"a": "[[[[[[{{{{"}', 1)
    assert not nested_deeper_than(b'{"a\\"[[[": "\\\\", "b": "]]]"}', 1)
    assert nested_deeper_than(b'{"a": [1]}', 1) and not nested_deeper_than(b'{"a": [1]}', 2)
    assert not nested_deeper_than(DEMOS, 4) and nested_deeper_than(DEMOS, 3)  # the page's strokes: 4 levels
    assert not nested_deeper_than(b"[" * 64 + b"]" * 64, 64) and nested_deeper_than(b"[" * 65 + b"]" * 65, 64)
    assert nested_deeper_than(b"[" * 65, 64) and nested_deeper_than(b"[{" * 40 + b"]" * 40, 64)  # unclosed
    assert not nested_deeper_than(b"[]" * 100_000, 1) and not nested_deeper_than(b"]" * 100, 1)


def test_64_levels_reach_the_app(trained):
    server, _ = trained
    status, _, answer = server.post("/api/trajectory", b"[" * 64 + b"]" * 64)
    assert status == 400 and answer["error"] == "request body: expected a JSON object"


def test_a_huge_number_is_a_json_error(trained):
    server, _ = trained
    status, _, answer = server.post("/api/trajectory", b'{"x": ' + b"9" * 5000 + b', "y": 1}')
    assert status == 400 and answer["error"].startswith("request body is not valid JSON")


# -- 500 ---------------------------------------------------------------------------------------------------

def test_a_handler_exception_is_a_short_500(trained, monkeypatch, capfd):
    server, _ = trained

    def boom(*args, **kwargs):
        raise RuntimeError("boom\n  at a second line")

    monkeypatch.setattr(server.app, "get_status", boom)
    monkeypatch.setattr(server.app, "trajectory", lambda payload: {"not json": object()})
    status, headers, answer = server.get("/api/status")
    assert status == 500 and answer == {"error": "internal error: RuntimeError: boom"}
    assert headers["connection"] == "close"
    status, _, answer = server.post("/api/trajectory", b'{"x": 1, "y": 2}')
    assert status == 500 and answer["error"].startswith("internal error: TypeError: Object of type object")
    assert "Traceback" in capfd.readouterr().err  # for whoever runs the server, not for the page
    monkeypatch.undo()
    assert server.get("/api/status")[0] == 200


# -- training limits and run backups -------------------------------------------------------------------------

@pytest.mark.parametrize("change, message", [
    ({"iterations": 999999999999}, "iterations 999999999999: must be a whole number in [1, 200000]"),
    ({"iterations": 1e300}, "iterations 1e+300: must be a whole number in [1, 200000]"),
    ({"goals": 10**30}, f"goals {10**30}: must be a whole number in [1, 20]"),
    ({"set": "grid=100000"}, "grid=100000: must be in [1, 300] for a training started from the page"),
    ({"set": "hidden=100000"}, "hidden=100000: must be in [1, 1024]"),
])
def test_a_training_beyond_the_limits_changes_nothing(trained, change, message):
    server, out = trained
    before = _snapshot(server, out)
    status, _, answer = server.post("/api/train", json.dumps({**TRAIN, **change}).encode())
    assert status == 400 and answer["error"].startswith(message), answer
    assert _snapshot(server, out) == before


def test_the_limits_hold_every_preset():
    from mamp_jax.config import PRESETS, preset

    for name in PRESETS:
        for method in api_module.PAGE_METHODS:
            assert api_module.limits_problem(preset(name, method)) is None, (name, method)
    assert set(TRAIN_LIMITS) <= {f.name for f in __import__("dataclasses").fields(PRESETS["tiny"])}


def test_retraining_keeps_the_previous_run(trained):
    server, out = trained
    run = out / "run"
    before = _hashes(run)
    status, _, answer = server.post("/api/train", json.dumps({**TRAIN, "iterations": 50}).encode())
    assert status == 200 and answer["state"] == "training"
    final = server.app.wait(180)
    assert final["state"] == "complete", final
    backups = sorted(out.glob("run.previous-*"))
    assert len(backups) == 1 and re.fullmatch(r"run\.previous-\d{8}-\d{6}-\d{6}", backups[0].name)
    assert _hashes(backups[0]) == before
    assert final["backup"] == str(backups[0]) and str(backups[0]) in final["message"]
    assert json.loads((run / "config.json").read_text())["config"]["iterations"] == 50
    assert not list(out.glob("run.training-*"))
    assert server.get("/api/field?box=0,0,640,480")[2]["run"]["iterations"] == 50  # the new run is shown


def test_a_failed_training_leaves_the_run_in_place(trained, monkeypatch):
    import mamp_jax.pipeline

    server, out = trained
    before = _hashes(out / "run")

    def fails(config, spec, out_dir, **kwargs):
        Path(out_dir).mkdir()
        (Path(out_dir) / "fault.json").write_text("{}")
        raise ValueError("the loss became NaN")

    monkeypatch.setattr(mamp_jax.pipeline, "train_job", fails)
    assert server.post("/api/train", json.dumps(TRAIN).encode())[0] == 200
    final = server.app.wait(60)
    failed = sorted(out.glob("run.failed-*"))
    assert final["state"] == "failed" and len(failed) == 1
    assert final["error"] == f"the loss became NaN (its folder: {failed[0]})"
    assert _hashes(out / "run") == before
    assert not list(out.glob("run.training-*"))


# -- recording backups ---------------------------------------------------------------------------------------

def test_saving_again_keeps_the_previous_recording(recorder):
    server, out = recorder
    status, _, answer = server.post("/api/demos", DEMOS)
    assert status == 200 and answer["backup"] is None
    first = _hashes(out)
    assert sorted(first) == ["demo_000.npy", "demo_001.npy", "demo_002.npy", "demo_003.npy", "recording.json"]

    status, _, answer = server.post("/api/demos", JUNK)
    assert status == 200, answer
    backup = Path(answer["backup"])
    assert backup.parent == out and re.fullmatch(r"backup-\d{8}-\d{6}-\d{6}", backup.name)
    assert _hashes(backup) == first  # the whole first recording, byte for byte
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == ["demo_000.npy", "recording.json"]
    for demos in (load_files(str(out / "demo_*.npy")), load_files(str(out)), load_spec(demo_spec(out))[0]):
        assert len(demos) == 1  # the backup is seen by none of the loaders
    assert len(App("record", out_dir=out).strokes) == 1

    second = {k: v for k, v in _hashes(out).items() if "/" not in k}
    status, _, answer = server.post("/api/demos", JUNK)  # the same strokes again: nothing to keep
    assert status == 200 and answer["backup"] is None
    assert len([p for p in out.iterdir() if p.is_dir()]) == 1
    assert {k: v for k, v in _hashes(out).items() if "/" not in k} == second

    status, _, answer = server.post("/api/demos", DEMOS)
    assert status == 200 and _hashes(Path(answer["backup"])) == second
    assert {k: v for k, v in _hashes(out).items() if "/" not in k} == first


def test_a_refused_save_keeps_the_recording(recorder):
    server, out = recorder
    assert server.post("/api/demos", DEMOS)[0] == 200
    before = _snapshot(server, out)
    status, _, answer = server.post("/api/demos", json.dumps({"strokes": [[[1, 1, 0]]], "canvas": CANVAS}).encode())
    assert status == 400 and answer["error"].startswith("stroke 1 (demo_000.npy): only 1 distinct point")
    assert _snapshot(server, out) == before


# -- the field cache and the rate limit ----------------------------------------------------------------------

def test_lru_cache_keeps_the_most_recent():
    cache = LruCache(2)
    cache.put("a", 1)
    cache.put("b", 2)
    assert cache.get("a") == 1  # now the most recent
    cache.put("c", 3)
    assert "b" not in cache and "a" in cache and "c" in cache and len(cache) == 2 and cache.get("b") is None


def test_token_bucket_refills_one_at_a_time():
    now = [0.0]
    bucket = TokenBucket(2, 10.0, clock=lambda: now[0])
    assert bucket.take() == 0.0 and bucket.take() == 0.0
    assert bucket.take() == pytest.approx(10.0)
    now[0] = 4.0
    assert bucket.take() == pytest.approx(6.0)
    now[0] = 10.0
    assert bucket.take() == 0.0 and bucket.take() == pytest.approx(10.0)
    now[0] = 1000.0
    assert bucket.take() == 0.0 and bucket.take() == 0.0 and bucket.take() > 0  # never more than the burst


@pytest.fixture
def cheap_fields(trained, monkeypatch):
    """The trained recorder's view with a field picture that costs nothing; the computations are counted."""
    server, _ = trained
    view = server.app._current_view()
    computed = []
    monkeypatch.setattr(view, "_compute_field", lambda box: computed.append(box) or {"box": list(box)})
    monkeypatch.setattr(view, "_cache", LruCache(FIELD_CACHE_SIZE))
    return server, view, computed


def test_the_field_cache_is_bounded(cheap_fields, monkeypatch):
    server, view, computed = cheap_fields
    monkeypatch.setattr(server.app, "field_budget", TokenBucket(1000, 10.0, clock=lambda: 0.0))
    boxes = [f"0,0,{100 + i},100" for i in range(3 * FIELD_CACHE_SIZE)]
    for box in boxes:
        status, _, answer = server.get(f"/api/field?box={box}")
        assert status == 200 and answer["box"] == [float(v) for v in box.split(",")]
        assert len(view._cache) <= FIELD_CACHE_SIZE
    assert len(view._cache) == FIELD_CACHE_SIZE and len(computed) == len(boxes)
    assert server.get(f"/api/field?box={boxes[-1]}")[0] == 200 and len(computed) == len(boxes)  # kept
    assert server.get(f"/api/field?box={boxes[0]}")[0] == 200 and len(computed) == len(boxes) + 1  # evicted


def test_new_field_boxes_are_rate_limited(cheap_fields, monkeypatch):
    server, view, computed = cheap_fields
    now = [0.0]
    monkeypatch.setattr(server.app, "field_budget", TokenBucket(3, 10.0, clock=lambda: now[0]))
    for i in range(3):
        assert server.get(f"/api/field?box=0,0,{200 + i},100")[0] == 200
    status, headers, answer = server.get("/api/field?box=0,0,300,100")
    assert status == 429 and headers["retry-after"] == "10" and answer["retry_after"] == 10
    assert answer["error"] == "box '0,0,300,100': too many new field pictures asked for; try again in 10 s"
    assert len(computed) == 3
    assert server.get("/api/field?box=0,0,200,100")[0] == 200  # a kept picture costs nothing: always sent
    now[0] = 10.0
    assert server.get("/api/field?box=0,0,300,100")[0] == 200 and len(computed) == 4


def test_the_default_field_rate_serves_the_page(tmp_path):
    """The page asks for one field per training or view and one per canvas resize: a burst of that is free."""
    assert api_module.FIELD_BURST >= 5 and api_module.FIELD_REFILL_S <= 10
    app = App("record", out_dir=tmp_path)
    assert all(app.field_budget.take() == 0.0 for _ in range(api_module.FIELD_BURST))
