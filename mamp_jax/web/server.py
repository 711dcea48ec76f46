"""The local HTTP server of ``mamp record`` and ``mamp view``: standard library only, on 127.0.0.1.

``GET /`` is ``page.html`` (one static page, its JavaScript inline: nothing is fetched from elsewhere);
``/api/...`` goes to :class:`~mamp_jax.web.api.App`.
"""

from __future__ import annotations

import errno
import json
import math
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qsl, urlsplit

from .api import App

HOST = "127.0.0.1"
MAX_BODY = 32 * 1024 * 1024  # bytes; a long pen recording is a few MB of JSON


def page_html() -> bytes:
    """The page (package data, so a non-editable install ships it)."""
    return resources.files(__package__).joinpath("page.html").read_bytes()


def _json_safe(value):
    """NaN/inf -> None, recursively (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _encode(obj) -> bytes:
    try:
        return json.dumps(obj, allow_nan=False).encode()
    except ValueError:
        return json.dumps(_json_safe(obj), allow_nan=False).encode()


def make_handler(app: App, page: bytes, quiet: bool = True):
    class Handler(BaseHTTPRequestHandler):
        server_version = "mamp"

        def _send(self, status: int, body: bytes, content_type: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self):  # noqa: N802 (the http.server API)
            url = urlsplit(self.path)
            if url.path in ("/", "/index.html"):
                return self._send(200, page, "text/html; charset=utf-8")
            if url.path == "/favicon.ico":
                return self._send(204, b"", "image/x-icon")
            status, obj = app.get(url.path, dict(parse_qsl(url.query)))
            self._send(status, _encode(obj), "application/json")

        def do_POST(self):  # noqa: N802
            length = int(self.headers.get("Content-Length") or 0)
            if length > MAX_BODY:
                return self._send(413, _encode({"error": f"request of {length} bytes, at most {MAX_BODY}"}),
                                  "application/json")
            body = self.rfile.read(length) if length else b""
            status, obj = app.post(urlsplit(self.path).path, body)
            self._send(status, _encode(obj), "application/json")

        def log_message(self, format, *args):  # noqa: A002
            if not quiet:
                super().log_message(format, *args)

    return Handler


class PortInUse(ValueError):
    """The port is taken; a ``ValueError`` so that ``mamp`` prints it and exits with code 2."""


def make_server(app: App, port: int = 0, quiet: bool = True) -> ThreadingHTTPServer:
    """The server bound to ``127.0.0.1:port`` (0: a free port; the bound one is ``server.server_port``).

    Raises:
        PortInUse: the port is taken (another ``mamp record``/``view``, or any other program).
    """
    if not 0 <= port <= 65535:
        raise ValueError(f"--port {port}: must be in 0..65535 (0 picks a free port)")
    try:
        server = ThreadingHTTPServer((HOST, port), make_handler(app, page_html(), quiet))
    except OSError as err:
        if err.errno in (errno.EADDRINUSE, errno.EACCES):
            why = "already in use" if err.errno == errno.EADDRINUSE else "not allowed for this user"
            raise PortInUse(f"--port {port}: {HOST}:{port} is {why} (another 'mamp record'/'mamp view'?); "
                            "choose another port, or --port 0 for a free one") from None
        raise
    server.daemon_threads = True
    return server


def start_in_thread(app: App, port: int = 0) -> tuple[ThreadingHTTPServer, str]:
    """Serves in a background thread (tests): ``(server, url)``; stop with ``server.shutdown()``."""
    server = make_server(app, port)
    threading.Thread(target=server.serve_forever, daemon=True, name="mamp-http").start()
    return server, f"http://{HOST}:{server.server_port}/"


def serve(app: App, port: int = 0, open_browser: bool = True, quiet: bool = True) -> int:
    """Serves until Ctrl-C; prints the address and, with ``open_browser``, opens it. Returns 0."""
    server = make_server(app, port, quiet)
    url = f"http://{HOST}:{server.server_port}/"
    what = f"recording into {app.out_dir}" if app.mode == "record" else f"viewing {app.run_dir}"
    print(f"mamp {app.mode}: {what}; open {url} (Ctrl-C stops)", flush=True)
    if open_browser:
        import webbrowser

        webbrowser.open(url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print(f"mamp {app.mode}: stopped", file=sys.stderr)
    finally:
        server.server_close()
    return 0
