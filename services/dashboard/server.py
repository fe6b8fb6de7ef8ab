"""The dashboard's web server: the page, a Server-Sent Events stream and JSON controls. Standard library only
(``http.server.ThreadingHTTPServer`` on its own thread); no Zenoh here: what a request does is up to the
``Handlers`` the service passes in.

    GET  /              the page (static/index.html)
    GET  /static/NAME   the page's other files
    GET  /events        SSE: ``snapshot`` first (with this page's client id), then ``live`` and ``status``
                        events as the service broadcasts them, and a ``: ping`` comment after a quiet second
    GET  /api/state     the snapshot as JSON (no client id)
    GET  /api/body/R    the body of robot R for the 3-D view (404 when it has none)
    POST /api/press     {button, pressed?, device?, client?}: a press of the virtual button box (device: which box)
    POST /api/pose      {entity, x, y, theta?, end?, client?}: a dragged marker
    POST /api/touch     {robot, sensor, pressed, client?}: a face of the drawn robot pressed or let go
    POST /api/motions   {robot, op, request?, client?}: an operation of the robot's motions service
    POST /api/release   {client}: the page is going away; release what it holds

Access (docs/SECURITY.md §5): on a loopback address and without a token, anyone on this machine may use the
page. Any other bind needs a token (given, or generated and logged once with the URL that carries it): every
request and event stream must show it as ``Authorization: Bearer T``, the cookie the page gets, or ``?token=T``
(which sets that cookie); otherwise 401. With ``tls`` (a certificate and its key) it serves HTTPS.

A handler's ``ValueError`` is a 400 reply ``{error}`` naming the field; anything else a 500. A page that
vanishes (closed tab, network gone) only ends its own stream: its client is dropped and ``client_gone`` runs.
A slow page loses old events (each client keeps the newest ``QUEUE_LEN``) and never slows the others.
"""
from __future__ import annotations

import hmac
import ipaddress
import itertools
import json
import logging
import secrets
import socket
import ssl
import threading
import urllib.parse
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Protocol

log = logging.getLogger("sbd.dashboard.http")

STATIC = Path(__file__).resolve().parent / "static"
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml", ".png": "image/png"}
MAX_BODY = 64 * 1024       # a control request is a few dozen bytes (our choice)
QUEUE_LEN = 64             # events a client may lag behind before the oldest are dropped (our choice: ~2.5 s)
PING_S = 1.0               # a quiet stream gets a comment this often, so a dead page is noticed (our choice)
WRITE_TIMEOUT_S = 5.0      # a page that takes no data for this long is dropped (our choice)
RETRY_MS = 1000            # SSE ``retry:``: how soon the browser reconnects after a lost stream (our choice)
COOKIE = "sbd_token"       # the cookie that carries the token for the page's own requests and event stream


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is reachable from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Handlers(Protocol):
    """What the service does for the server."""

    def snapshot(self) -> dict: ...

    def press(self, client: str | None, button: str, pressed: bool | None, device: str | None = None) -> dict: ...

    def pose(self, client: str | None, entity: str, x: float, y: float, theta: float | None,
             end: bool) -> dict: ...

    def release(self, client: str) -> dict: ...

    def body(self, robot: str) -> dict: ...

    def touch(self, client: str | None, robot: str, sensor: str, pressed: bool) -> dict: ...

    def motions(self, client: str | None, robot: str, op: str, request: dict) -> dict: ...

    def client_gone(self, client: str) -> None: ...


class SseClient:
    """One connected page: a bounded queue of encoded events."""

    def __init__(self, cid: str) -> None:
        self.id = cid
        self.dropped = 0
        self.closed = False
        self._items: deque[bytes] = deque(maxlen=QUEUE_LEN)
        self._cond = threading.Condition()

    def push(self, chunk: bytes) -> None:
        with self._cond:
            if len(self._items) == QUEUE_LEN:
                self.dropped += 1
            self._items.append(chunk)
            self._cond.notify()

    def take(self, timeout: float) -> list[bytes]:
        """What is queued, waiting up to ``timeout`` for something; [] on a quiet stream or when closed."""
        with self._cond:
            if not self._items and not self.closed:
                self._cond.wait(timeout)
            out = list(self._items)
            self._items.clear()
            return out

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


def sse_event(event: str, data: dict) -> bytes:
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'), allow_nan=False)}\n\n".encode()


class _HTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    dashboard: "DashboardServer"

    def handle_error(self, request, client_address) -> None:  # a page that went away mid-reply is normal
        log.debug("request from %s failed", client_address, exc_info=True)


class _HTTP6Server(_HTTPServer):
    address_family = socket.AF_INET6


class DashboardServer:
    """The HTTP server and its SSE clients; ``start`` serves on a daemon thread, ``close`` ends everything."""

    def __init__(self, host: str, port: int, handlers: Handlers, static_dir: Path = STATIC,
                 token: str | None = None, tls: tuple[str, str] | None = None) -> None:
        cls = _HTTP6Server if ":" in host else _HTTPServer
        self._httpd = cls((host, port), _Handler)  # OSError if the address is taken
        self._httpd.dashboard = self
        self.tls = tls is not None
        if tls is not None:
            context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
            context.load_cert_chain(*tls)
            # the handshake runs on the request's thread: a slow client never holds up accept()
            self._httpd.socket = context.wrap_socket(self._httpd.socket, server_side=True,
                                                     do_handshake_on_connect=False)
        generated = token is None and not is_loopback(host)
        self.token = secrets.token_urlsafe(24) if generated else token  # None: no check (loopback only)
        self.handlers = handlers
        self.static_dir = static_dir
        self.host = host
        self.port = self._httpd.server_address[1]
        self.closing = False
        self.dropped = 0            # events dropped for clients that lagged (those gone included)
        self.served = 0             # SSE streams served since the start
        self._clients: dict[str, SseClient] = {}
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._thread: threading.Thread | None = None

        if generated:
            log.warning("the dashboard listens on %s: open it with its token, %s", host, self.login_url)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{'https' if self.tls else 'http'}://{host}:{self.port}/"

    @property
    def login_url(self) -> str:
        """The page's address with the token (what a browser opens first; it keeps the token as a cookie)."""
        return self.url + (f"?token={urllib.parse.quote(self.token)}" if self.token else "")

    def authorised(self, authorization: str | None, cookie: str | None, query: str) -> bool:
        """Whether a request shows the token (always, when there is none)."""
        if self.token is None:
            return True
        shown = []
        if authorization and authorization.startswith("Bearer "):
            shown.append(authorization[len("Bearer "):].strip())
        for part in (cookie or "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == COOKIE:
                shown.append(value)
        shown += urllib.parse.parse_qs(query).get("token", [])
        return any(hmac.compare_digest(s.encode(), self.token.encode()) for s in shown)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="dashboard-http", daemon=True)
        self._thread.start()

    def client_count(self) -> int:
        with self._lock:
            return len(self._clients)

    def broadcast(self, event: str, data: dict) -> None:
        """Queue one event for every connected page (encoded once)."""
        with self._lock:
            clients = list(self._clients.values())
        if not clients:
            return
        chunk = sse_event(event, data)
        for client in clients:
            client.push(chunk)

    def close(self) -> None:
        self.closing = True
        with self._lock:
            clients = list(self._clients.values())
        for client in clients:
            client.close()
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(5)
        self._httpd.server_close()

    # -- used by the request handler -----------------------------------------------------------------------
    def _add_client(self) -> SseClient:
        client = SseClient(f"c{next(self._ids)}")
        with self._lock:
            self._clients[client.id] = client
            self.served += 1
        return client

    def _remove_client(self, client: SseClient) -> None:
        with self._lock:
            self._clients.pop(client.id, None)
            self.dropped += client.dropped
        try:
            self.handlers.client_gone(client.id)
        except Exception:
            log.warning("client_gone(%s) failed", client.id, exc_info=True)


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive: a dragging page POSTs 40 times a second
    disable_nagle_algorithm = True  # headers and body go in two writes: Nagle + delayed ACK would add 40 ms
    server: _HTTPServer

    def log_message(self, format: str, *args) -> None:
        log.debug("%s " + format, self.address_string(), *args)

    def _allowed(self) -> bool:
        """Check the token (docs/SECURITY.md §5); a refused request gets 401 and nothing else."""
        query = self.path.split("?", 1)[1] if "?" in self.path else ""
        dash = self.server.dashboard
        if dash.authorised(self.headers.get("Authorization"), self.headers.get("Cookie"), query):
            return True
        self.close_connection = True
        self._json(401, {"error": "this dashboard needs its token (Authorization: Bearer T, or ?token=T)"})
        return False

    def _token_cookie(self) -> None:
        """A page opened with ``?token=`` keeps it as a cookie for its own requests and event stream."""
        dash = self.server.dashboard
        if dash.token is not None and "token=" in self.path:
            secure = "; Secure" if dash.tls else ""
            self.send_header("Set-Cookie", f"{COOKIE}={dash.token}; Path=/; HttpOnly; SameSite=Strict{secure}")

    # -- GET -----------------------------------------------------------------------------------------------
    def do_GET(self) -> None:
        if not self._allowed():
            return
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            self._file("index.html")
        elif path.startswith("/static/"):
            self._file(path[len("/static/"):])
        elif path == "/events":
            self._events()
        elif path == "/favicon.ico":
            self.send_response(204)
            self.send_header("Content-Length", "0")
            self.end_headers()
        elif path == "/api/state":
            self._json(200, self.server.dashboard.handlers.snapshot())
        elif path.startswith("/api/body/"):
            try:
                self._json(200, self.server.dashboard.handlers.body(path[len("/api/body/"):]))
            except LookupError as exc:
                self._json(404, {"error": str(exc)})
        else:
            self._json(404, {"error": f"no such page: {path}"})

    def _file(self, name: str) -> None:
        dash = self.server.dashboard
        target = dash.static_dir / name
        if "/" in name or name.startswith(".") or target.suffix not in CONTENT_TYPES or not target.is_file():
            self._json(404, {"error": f"no such file: {name}"})
            return
        body = target.read_bytes()
        self.send_response(200)
        self.send_header("Content-Type", CONTENT_TYPES[target.suffix])
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-cache")  # a restarted dashboard may serve a newer page
        self._token_cookie()
        self.end_headers()
        self.wfile.write(body)

    def _events(self) -> None:
        dash = self.server.dashboard
        client = dash._add_client()
        self.close_connection = True  # the stream ends with the connection
        try:
            snapshot = dash.handlers.snapshot()
            snapshot["client"] = client.id
            self.connection.settimeout(WRITE_TIMEOUT_S)
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-cache")
            self.send_header("Connection", "close")
            self.end_headers()
            self.wfile.write(f"retry: {RETRY_MS}\n\n".encode() + sse_event("snapshot", snapshot))
            self.wfile.flush()
            while not dash.closing and not client.closed:
                chunks = client.take(PING_S)
                self.wfile.write(b"".join(chunks) if chunks else b": ping\n\n")
                self.wfile.flush()
        except OSError:  # the page went away (BrokenPipe, ConnectionReset, timeout)
            pass
        finally:
            dash._remove_client(client)

    # -- POST ----------------------------------------------------------------------------------------------
    def do_POST(self) -> None:
        if not self._allowed():
            return
        path = self.path.split("?", 1)[0]
        routes = {"/api/press": self._press, "/api/pose": self._pose, "/api/touch": self._touch,
                  "/api/release": self._release, "/api/motions": self._motions}
        route = routes.get(path)
        if route is None:
            self._json(404, {"error": f"no such control: {path}"})
            return
        try:
            body = self._body()
            self._json(200, route(body))
        except ValueError as exc:
            self._json(400, {"error": str(exc)})
        except Exception as exc:
            log.warning("%s failed", path, exc_info=True)
            self._json(500, {"error": f"{type(exc).__name__}: {exc}"})

    def _body(self) -> dict:
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            raise ValueError("bad Content-Length") from None
        if length > MAX_BODY:
            raise ValueError(f"body of {length} bytes is over {MAX_BODY}")
        raw = self.rfile.read(length) if length > 0 else b""
        try:
            body = json.loads(raw or b"{}")
        except ValueError:
            raise ValueError("body: not JSON") from None
        if not isinstance(body, dict):
            raise ValueError("body: expected a JSON object")
        return body

    def _press(self, body: dict) -> dict:
        pressed = body.get("pressed")
        if pressed is not None and not isinstance(pressed, bool):
            raise ValueError("field 'pressed': expected true or false")
        device = _text(body, "device") if body.get("device") is not None else None  # a robot's own box
        return self.server.dashboard.handlers.press(_client(body), _text(body, "button"), pressed, device)

    def _pose(self, body: dict) -> dict:
        theta = _number(body, "theta") if body.get("theta") is not None else None
        end = body.get("end", False)
        if not isinstance(end, bool):
            raise ValueError("field 'end': expected true or false")
        return self.server.dashboard.handlers.pose(_client(body), _text(body, "entity"), _number(body, "x"),
                                                   _number(body, "y"), theta, end)

    def _touch(self, body: dict) -> dict:
        pressed = body.get("pressed")
        if not isinstance(pressed, bool):
            raise ValueError("field 'pressed': expected true or false")
        return self.server.dashboard.handlers.touch(_client(body), _text(body, "robot"), _text(body, "sensor"),
                                                    pressed)

    def _motions(self, body: dict) -> dict:
        request = body.get("request", {})
        if not isinstance(request, dict):
            raise ValueError("field 'request': expected a JSON object")
        return self.server.dashboard.handlers.motions(_client(body), _text(body, "robot"), _text(body, "op"),
                                                      request)

    def _release(self, body: dict) -> dict:
        return self.server.dashboard.handlers.release(_text(body, "client"))

    def _json(self, code: int, data: dict) -> None:
        body = json.dumps(data, separators=(",", ":"), allow_nan=False).encode()
        try:
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            self.wfile.write(body)
        except OSError:
            self.close_connection = True


def _text(body: dict, name: str) -> str:
    value = body.get(name)
    if not isinstance(value, str) or not value:
        raise ValueError(f"field {name!r}: expected a non-empty string")
    return value


def _number(body: dict, name: str) -> float:
    value = body.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"field {name!r}: expected a number")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"field {name!r}: non-finite number")
    return value


def _client(body: dict) -> str | None:
    value = body.get("client")
    return value if isinstance(value, str) and value else None
