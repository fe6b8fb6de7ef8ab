"""The dashboard's web server: a token on every request and event stream when it has one (always off
loopback), and HTTPS with the certificates of ``sbd security init`` (docs/SECURITY.md §5)."""
from __future__ import annotations

import json
import ssl
import urllib.error
import urllib.request

import pytest

from sbd import security
from services.dashboard.server import DashboardServer, is_loopback


class Handlers:
    """The least a server needs: a snapshot, and a press that is recorded."""

    def __init__(self) -> None:
        self.presses: list[str] = []

    def snapshot(self) -> dict:
        return {"mode": "idle"}

    def press(self, client, button, pressed, device=None) -> dict:
        self.presses.append(button)
        return {"ok": True}

    def client_gone(self, client) -> None:
        pass


@pytest.fixture
def served():
    made: list[DashboardServer] = []

    def start(host: str = "127.0.0.1", **kwargs) -> DashboardServer:
        server = DashboardServer(host, 0, Handlers(), **kwargs)
        server.start()
        made.append(server)
        return server

    yield start
    for server in made:
        server.close()


def fetch(url: str, headers: dict | None = None, data: dict | None = None, context=None) -> tuple[int, dict, str]:
    body = json.dumps(data).encode() if data is not None else None
    req = urllib.request.Request(url, data=body, headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=5, context=context) as resp:
            return resp.status, dict(resp.headers), resp.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, dict(exc.headers), exc.read().decode()


def test_loopback_needs_no_token_and_any_other_bind_gets_one():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20") and not is_loopback("lab-pc")


def test_every_request_and_the_event_stream_need_the_token(served):
    server = served(token="s3cret")
    url = f"http://127.0.0.1:{server.port}/"
    for path in ("", "api/state", "events", "static/dashboard.js"):
        assert fetch(url + path)[0] == 401, path
    assert fetch(url + "api/press", data={"button": "training"})[0] == 401
    assert fetch(url + "api/state", {"Authorization": "Bearer wrong"})[0] == 401
    assert server.handlers.presses == []
    code, _, body = fetch(url + "api/state", {"Authorization": "Bearer s3cret"})
    assert code == 200 and json.loads(body) == {"mode": "idle"}
    code, headers, _ = fetch(server.login_url)
    assert code == 200 and "sbd_token=s3cret" in headers["Set-Cookie"] and "HttpOnly" in headers["Set-Cookie"]
    assert fetch(url + "api/press", {"Cookie": "sbd_token=s3cret"}, {"button": "training"})[0] == 200
    assert server.handlers.presses == ["training"]
    with urllib.request.urlopen(urllib.request.Request(url + "events", headers={"Cookie": "sbd_token=s3cret"}),
                                timeout=5) as stream:
        assert stream.status == 200
        assert [stream.readline() for _ in range(3)][2] == b"event: snapshot\n"  # after retry: and a blank line


def test_a_bind_beyond_loopback_generates_a_token(served, caplog):
    server = served("0.0.0.0")
    assert server.token and len(server.token) >= 24
    assert server.login_url in caplog.text  # logged once, with the address that carries it
    url = f"http://127.0.0.1:{server.port}/api/state"
    assert fetch(url)[0] == 401
    assert fetch(url, {"Authorization": f"Bearer {server.token}"})[0] == 200
    assert served().token is None, "loopback without --token: no check (as before)"


def test_https_with_the_dashboard_certificate(served, tmp_path):
    security.init(tmp_path, identities=[security.DASHBOARD])
    server = served(token="t", tls=(str(tmp_path / "dashboard.crt"), str(tmp_path / "dashboard.key")))
    assert server.url.startswith("https://")
    context = ssl.create_default_context(cafile=str(tmp_path / "ca.crt"))
    code, _, _ = fetch(f"https://127.0.0.1:{server.port}/api/state", {"Authorization": "Bearer t"}, context=context)
    assert code == 200
    with pytest.raises(urllib.error.URLError):  # a client that does not trust the lab's CA
        fetch(f"https://127.0.0.1:{server.port}/api/state", context=ssl.create_default_context())
