"""The local HTTP server of ``mamp record`` and ``mamp view``: standard library only, on 127.0.0.1.

``GET /?token=...`` is ``page.html`` (one static page, its JavaScript inline: nothing is fetched from
elsewhere); ``/api/...`` goes to :class:`~mamp_jax.web.api.App`. Other web pages the same browser shows
must not be able to use it, so every request is checked here before the app sees it:

- ``Host`` must be ``127.0.0.1:PORT`` or ``localhost:PORT`` (else 421): a DNS-rebinding page reaches the
  port under its own host name;
- the page needs the session's secret token in its query (else 403, plain text), and every other request
  in the ``X-Mamp-Token`` header (else 403): a cross-origin page cannot read the token, and a custom
  header makes its browser ask the server's permission first (a CORS preflight), which is never given;
- a ``POST`` with an ``Origin`` other than this server's, or a ``Sec-Fetch-Site`` of ``cross-site`` or
  ``same-site``, is refused (403);
- a ``POST`` body must be ``application/json`` (else 415) of a valid ``Content-Length`` (missing or
  chunked: 411, not a whole number: 400, over :data:`MAX_BODY`: 413), nested at most
  :data:`MAX_JSON_DEPTH` levels (else 400).

Any exception of a handler is answered ``500 {"error": "internal error: Type: message"}`` (its traceback
goes to the server's stderr). Every error answer closes the connection, so an unread body is never taken
for the next request.
"""

from __future__ import annotations

import errno
import hmac
import re
import secrets
import sys
import threading
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, parse_qsl, urlsplit

from .. import jsonio
from .api import App

HOST = "127.0.0.1"
MAX_BODY = 32 * 1024 * 1024  # bytes; a long pen recording is a few MB of JSON
MAX_JSON_DEPTH = 64  # nesting levels of a request body; the page's deepest (the strokes) is 4
TOKEN_HEADER = "X-Mamp-Token"
PAGE_PATHS = ("/", "/index.html")
SOCKET_TIMEOUT_S = 60  # a client that stops sending mid-request frees its thread after this
MAX_ERROR_CHARS = 200  # of an internal error's message sent to the page
_JSON_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_EMPTY_PAIR = re.compile(rb"\[\]|\{\}")
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")


def page_html() -> bytes:
    """The page (package data, so a non-editable install ships it)."""
    return resources.files(__package__).joinpath("page.html").read_bytes()


def _encode(obj) -> bytes:
    return jsonio.dumps(obj).encode()


# -- the checks: each raises Refused, or returns ------------------------------------------------------------

class Refused(Exception):
    """A request answered ``status`` ``{"error": message}`` before the app sees it."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def local_hosts(port: int) -> frozenset[str]:
    """The ``Host`` values of this server: ``127.0.0.1:PORT`` and ``localhost:PORT`` (also bare on port 80)."""
    names = ("127.0.0.1", "localhost")
    return frozenset([f"{name}:{port}" for name in names] + (list(names) if port == 80 else []))


def same_token(given: str | None, token: str) -> bool:
    """Whether ``given`` is ``token``, compared in constant time."""
    if given is None:
        return False
    return hmac.compare_digest(given.encode("utf-8", "surrogateescape"), token.encode())


def check_host(host: str | None, port: int) -> None:
    if (host or "").strip().lower() not in local_hosts(port):
        raise Refused(421, f"Host {host!r}: this server answers only to 127.0.0.1:{port} or localhost:{port}")


def check_token(given: str | None, token: str) -> None:
    if not same_token(given, token):
        what = "missing" if not given else "wrong"
        raise Refused(403, f"{what} {TOKEN_HEADER} header: open the address that 'mamp record' or 'mamp view' "
                           "printed (it carries this session's token)")


def check_origin(origin: str | None, fetch_site: str | None, port: int) -> None:
    """A state-changing request must come from this server's own page (or from no page at all)."""
    if origin is not None and origin.strip().lower() not in {f"http://{h}" for h in local_hosts(port)}:
        raise Refused(403, f"Origin {origin!r}: only this server's own page may send this request")
    if (fetch_site or "").strip().lower() in ("cross-site", "same-site"):
        raise Refused(403, f"Sec-Fetch-Site {fetch_site!r}: only this server's own page may send this request")


def check_content_type(content_type: str | None) -> None:
    if (content_type or "").split(";", 1)[0].strip().lower() != "application/json":
        raise Refused(415, f"Content-Type {content_type!r}: expected application/json")


def body_length(lengths: list[str] | None, transfer_encoding: str | None) -> int:
    """The body's length in bytes from the ``Content-Length`` header values (one length, at most
    :data:`MAX_BODY`)."""
    if transfer_encoding is not None:
        raise Refused(411, f"Transfer-Encoding {transfer_encoding!r}: not accepted; send a Content-Length")
    if not lengths:
        raise Refused(411, "no Content-Length: a request body needs one")
    values = {v.strip() for v in lengths}
    if len(values) > 1:
        raise Refused(400, f"Content-Length {', '.join(sorted(values))}: several different lengths")
    value = values.pop()
    if not (value.isascii() and value.isdigit()):
        raise Refused(400, f"Content-Length {value!r}: expected a whole number of bytes >= 0")
    if int(value) > MAX_BODY:
        raise Refused(413, f"request of {int(value)} bytes, at most {MAX_BODY}")
    return int(value)


def nested_deeper_than(body: bytes, limit: int) -> bool:
    """Whether the JSON text ``body`` nests arrays/objects more than ``limit`` levels deep, found without
    parsing it (a deep enough document exhausts a recursive parser): strings dropped, only the brackets
    kept, then the innermost ``[]``/``{}`` pairs removed, ``limit`` rounds at most."""
    brackets = _JSON_STRING.sub(b"", body).translate(None, _NOT_BRACKETS)
    for _ in range(limit):
        brackets, removed = _EMPTY_PAIR.subn(b"", brackets)
        if not removed:
            break
    if _EMPTY_PAIR.search(brackets):  # a pair left after `limit` rounds: one level more
        return True
    return brackets.count(b"[") + brackets.count(b"{") > limit  # unclosed: a parser descends into each


def check_depth(body: bytes) -> None:
    if nested_deeper_than(body, MAX_JSON_DEPTH):
        raise Refused(400, f"request body: JSON nested deeper than {MAX_JSON_DEPTH} levels")


def internal_error(err: BaseException) -> str:
    """The one line an unexpected exception gets in its 500 answer (no traceback: that is for stderr)."""
    detail = (str(err).strip().splitlines() or [""])[0]
    return f"internal error: {type(err).__name__}{': ' + detail if detail else ''}"[:MAX_ERROR_CHARS]


# -- the handler ---------------------------------------------------------------------------------------------

def make_handler(app: App, page: bytes, token: str, quiet: bool = True):
    class Handler(BaseHTTPRequestHandler):
        server_version = "mamp"
        timeout = SOCKET_TIMEOUT_S
        answered = False

        def _send(self, status: int, body: bytes, content_type: str, headers: dict | None = None) -> None:
            self.answered = True
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.send_header("Referrer-Policy", "no-referrer")  # the page's address holds the token
            for key, value in (headers or {}).items():
                self.send_header(key, value)
            if status >= 400:  # an error may leave a body unread: never take it for the next request
                self.close_connection = True
                self.send_header("Connection", "close")
            self.end_headers()
            self.wfile.write(body)

        def _send_json(self, status: int, obj: dict) -> None:
            headers = {"Retry-After": str(obj["retry_after"])} if status == 429 and "retry_after" in obj else None
            self._send(status, _encode(obj), "application/json", headers)

        def _guarded(self, handle) -> None:
            """Runs ``handle``: a refusal is answered as such, any other exception 500 with one line (its
            traceback printed here)."""
            self.answered = False
            try:
                handle()
            except Refused as refused:
                self._send_json(refused.status, {"error": str(refused)})
            except Exception as err:
                traceback.print_exc(file=sys.stderr)
                self.close_connection = True
                if not self.answered:
                    try:
                        self._send_json(500, {"error": internal_error(err)})
                    except OSError:  # the client has gone
                        pass

        def do_GET(self):  # noqa: N802 (the http.server API)
            self._guarded(self._get)

        def do_POST(self):  # noqa: N802
            self._guarded(self._post)

        def _get(self) -> None:
            url = urlsplit(self.path)
            port = self.server.server_port
            check_host(self.headers.get("Host"), port)
            if url.path in PAGE_PATHS:
                return self._get_page(parse_qs(url.query).get("token", [None])[0], port)
            if url.path == "/favicon.ico":
                return self._send(204, b"", "image/x-icon")
            check_token(self.headers.get(TOKEN_HEADER), token)
            self._send_json(*app.get(url.path, dict(parse_qsl(url.query))))

        def _get_page(self, given: str | None, port: int) -> None:
            if not same_token(given, token):
                text = (f"mamp: this page needs its token: open the address that 'mamp record' or 'mamp view' "
                        f"printed (http://{HOST}:{port}/?token=...)\n")
                return self._send(403, text.encode(), "text/plain; charset=utf-8")
            self._send(200, page, "text/html; charset=utf-8")

        def _post(self) -> None:
            h, port = self.headers, self.server.server_port
            try:
                check_host(h.get("Host"), port)
                check_token(h.get(TOKEN_HEADER), token)
                check_origin(h.get("Origin"), h.get("Sec-Fetch-Site"), port)
                check_content_type(h.get("Content-Type"))
            except Refused:
                self._discard_body()
                raise
            length = body_length(h.get_all("Content-Length"), h.get("Transfer-Encoding"))
            body = self.rfile.read(length) if length else b""
            if len(body) < length:
                raise Refused(400, f"request body: {len(body)} of its {length} bytes arrived")
            check_depth(body)
            self._send_json(*app.post(urlsplit(self.path).path, body))

        def _discard_body(self) -> None:
            """Reads a refused request's body (if its length is valid) and drops it: closing the connection
            with it unread would reset it, and the client would see no answer."""
            try:
                left = body_length(self.headers.get_all("Content-Length"), self.headers.get("Transfer-Encoding"))
            except Refused:
                return
            while left > 0:
                chunk = self.rfile.read(min(left, 1 << 16))
                if not chunk:
                    return
                left -= len(chunk)

        def log_message(self, format, *args):  # noqa: A002
            if not quiet:
                super().log_message(format, *args)

    return Handler


class PortInUse(ValueError):
    """The port is taken; a ``ValueError`` so that ``mamp`` prints it and exits with code 2."""


class AppServer(ThreadingHTTPServer):
    """The server of one session: ``token`` is its secret, ``url`` the page's address carrying it."""

    daemon_threads = True
    token: str

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.server_port}/?token={self.token}"


def make_server(app: App, port: int = 0, quiet: bool = True) -> AppServer:
    """The server bound to ``127.0.0.1:port`` (0: a free port; the bound one is ``server.server_port``),
    with a fresh secret token (``server.token``, in ``server.url``).

    Raises:
        PortInUse: the port is taken (another ``mamp record``/``view``, or any other program).
    """
    if not 0 <= port <= 65535:
        raise ValueError(f"--port {port}: must be in 0..65535 (0 picks a free port)")
    token = secrets.token_urlsafe(32)
    try:
        server = AppServer((HOST, port), make_handler(app, page_html(), token, quiet))
    except OSError as err:
        if err.errno in (errno.EADDRINUSE, errno.EACCES):
            why = "already in use" if err.errno == errno.EADDRINUSE else "not allowed for this user"
            raise PortInUse(f"--port {port}: {HOST}:{port} is {why} (another 'mamp record'/'mamp view'?); "
                            "choose another port, or --port 0 for a free one") from None
        raise
    server.token = token
    return server


def start_in_thread(app: App, port: int = 0) -> tuple[AppServer, str]:
    """Serves in a background thread (tests): ``(server, url)``, the url with the token; stop with
    ``server.shutdown()``."""
    server = make_server(app, port)
    threading.Thread(target=server.serve_forever, daemon=True, name="mamp-http").start()
    return server, server.url


def serve(app: App, port: int = 0, open_browser: bool = True, quiet: bool = True) -> int:
    """Serves until Ctrl-C; prints the address (with its token) and, with ``open_browser``, opens it. Returns 0."""
    server = make_server(app, port, quiet)
    what = f"recording into {app.out_dir}" if app.mode == "record" else f"viewing {app.run_dir}"
    print(f"mamp {app.mode}: {what}; open {server.url} (Ctrl-C stops)", flush=True)
    if open_browser:
        import webbrowser

        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print(f"mamp {app.mode}: stopped", file=sys.stderr)
    finally:
        server.server_close()
    return 0
