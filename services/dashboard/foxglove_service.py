"""``sbd run foxglove [--ws 127.0.0.1:8765] [--arena 6]``: the live session in the Foxglove app.

Follows every publication of the session (``sbd/<session>/**`` but ``srv/`` and ``alive/``, as ``sbd record``
does) and serves it with the Foxglove SDK's WebSocket server: the channels of ``services/dashboard/foxglove``
(a JSON-schema'd channel per key, ``/pose/*``, ``/tf``, ``/joints/*``, ``/arena``), each advertised when its
first message arrives. Open Foxglove → "Open connection" → ``ws://HOST:PORT`` (status ``url`` is the link that
does it; docs/FOXGLOVE.md §3). The server speaks the Foxglove WebSocket protocol under its subprotocol name
``foxglove.sdk.v1``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import foxglove

from common.config import CommonOptions, ConfigError, option
from common.service import Service
from services.dashboard.foxglove import SessionLog
from services.dashboard.service import parse_http
from services.dashboard.state import DashboardConfig

SKIP = ("srv", "alive")  # queryables and liveliness tokens are not publications


def parse_ws(value: str) -> tuple[str, int]:
    """``--ws HOST:PORT`` → (host, port), as the dashboard's ``--http``; ConfigError naming the option."""
    try:
        return parse_http(value)
    except ConfigError:
        raise ConfigError(f"option 'ws': expected HOST:PORT such as 127.0.0.1:8765, got {value!r}") from None


@dataclass
class FoxgloveOptions(CommonOptions):
    ws: str = option("127.0.0.1:8765", "HOST:PORT of the WebSocket server Foxglove connects to (8765: Foxglove's "
                                       "default; port 0: any free port)", metavar="HOST:PORT")
    arena: float = option(DashboardConfig.arena_m, "side of the square arena drawn in /arena, m", gt=0)

    def validate(self) -> None:
        super().validate()
        parse_ws(self.ws)


class FoxgloveBridge(Service):
    """The session, live, over the Foxglove WebSocket protocol."""

    name = "foxglove"
    Options = FoxgloveOptions
    rate_hz = 10.0  # the scene's updates (at most 5 Hz, SCENE_STEP_S) go out from here when nothing arrives

    def __init__(self, options: FoxgloveOptions) -> None:
        super().__init__(options)
        self.server: Any = None
        self.sessionlog: SessionLog | None = None
        self._sub: Any = None

    def setup(self) -> None:
        host, port = parse_ws(self.options.ws)
        context = foxglove.Context()  # this bridge's channels only (a test may run several in one process)
        self.sessionlog = SessionLog(context, DashboardConfig(arena_m=self.options.arena))
        self.server = foxglove.start_server(name=f"sbd {self.bus.config.session}", host=host, port=port,
                                            context=context)
        prefix = self.bus.keys.prefix + "/"
        sessionlog = self.sessionlog

        def on_sample(sample: Any) -> None:  # a Zenoh thread
            received = time.time()
            key = str(sample.key_expr)
            if key[len(prefix):].split("/", 1)[0] in SKIP:
                return
            sessionlog.write(key, sample.payload.to_bytes(), received)

        # raw bytes of every key: the bus layer's subscriptions decode one channel each
        self._sub = self.bus.session.declare_subscriber(self.bus.keys.everything(), on_sample)
        self.log.info("Foxglove WebSocket server on ws://%s:%d (%s)", host, self.server.port, self.server.app_url())

    def tick(self, now: float) -> None:
        self.sessionlog.update_scene(now)

    def status(self) -> dict:
        if self.server is None:
            return {}
        host, _ = parse_ws(self.options.ws)
        return {"ws": f"ws://{host}:{self.server.port}", "url": self.server.app_url(),
                "messages": self.sessionlog.total, "invalid": self.sessionlog.invalid,
                "keys": len(self.sessionlog.counts)}

    def teardown(self) -> None:
        if self._sub is not None:
            self._sub.undeclare()
        if self.sessionlog is not None:
            self.sessionlog.close()
        if self.server is not None:
            self.server.stop()
