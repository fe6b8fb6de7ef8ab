"""The Zenoh layer every service uses: session factory, publishers with per-channel QoS, validating
subscribers that count rejections per key, queryables, queries and liveliness.

docs/ZENOH.md says why: peers only talk to peers they are connected to (gossip finds them),
callbacks run on Zenoh's threads (keep them short; never let an exception reach Zenoh), and a session must
be closed or the process hangs at exit.
"""
from __future__ import annotations

import json
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable

import zenoh

from common import messages
from common.keys import Keys
from common.log import RateLimitedLog, get_logger
from common.timing import RateMeter

log = get_logger("sbd.bus")

# State streams want the newest value, fast: drop under congestion. Commands and events must arrive.
STREAMS = {"pose", "joints", "points", "pixels", "state", "target"}
QOS: dict[str, dict[str, Any]] = {
    **{c: {"congestion_control": zenoh.CongestionControl.DROP, "priority": zenoh.Priority.REAL_TIME,
           "express": True} for c in STREAMS},
    "cmd": {"congestion_control": zenoh.CongestionControl.BLOCK, "priority": zenoh.Priority.REAL_TIME,
            "express": True},
    **{c: {"congestion_control": zenoh.CongestionControl.BLOCK, "priority": zenoh.Priority.INTERACTIVE_HIGH,
           "express": True} for c in ("mode", "ui/event", "action", "device/button", "device/led")},
}
ENCODING = zenoh.Encoding(messages.ENCODING)


# Why secure mode is client only (docs/SECURITY.md §2): a peer connects to other peers directly, around the
# router, so nothing would check what it sends.
PEER_REFUSED = ("secure mode (--tls) runs services in client mode only: peers connect to each other directly "
                "and would bypass the router's access control; use --mode client --connect tls/ROUTER:PORT")


@dataclass
class TlsConfig:
    """Mutual TLS with certificates of one private CA (``sbd security init``, docs/SECURITY.md §1)."""

    ca: str                 # the CA certificate (PEM) every peer's certificate must chain to
    cert: str               # this session's certificate (PEM): its common name is its identity in the ACL
    key: str                # its private key (PKCS#8 PEM)
    verify_name: bool = True  # check the router's certificate names the host connected to (our choice: on)


@dataclass
class UserPassword:
    """Zenoh's ``usrpwd`` authentication (weaker than certificates: combine with TLS; docs/SECURITY.md §4)."""

    user: str
    password: str
    dictionary: str | None = None  # a router: the file of ``user:password`` lines it accepts


@dataclass
class _ProcessSecurity:
    tls: TlsConfig | None = None
    usrpwd: UserPassword | None = None


# what every BusConfig of this process gets unless told otherwise (`sbd run --tls`, set by `use_security`)
_process = _ProcessSecurity()


def use_security(tls: TlsConfig | None = None, usrpwd: UserPassword | None = None) -> None:
    """Make ``tls`` and ``usrpwd`` the default of every ``BusConfig`` made afterwards in this process (the
    ``sbd`` command calls it once, before the service builds its bus)."""
    _process.tls, _process.usrpwd = tls, usrpwd


@dataclass
class BusConfig:
    """How to join the Zenoh network."""

    session: str = "default"          # sbd session id: the second element of every key
    mode: str = "peer"                 # peer | client | router
    connect: list[str] = field(default_factory=list)  # endpoints such as tcp/127.0.0.1:7447
    listen: list[str] = field(default_factory=list)
    multicast_scouting: bool = False   # off by default: multicast leaks between unrelated runs (docs/ZENOH.md §1)
    gossip: bool = True                # peers find each other through the first peer they reach (docs/ZENOH.md §1)
    tls: TlsConfig | None = field(default_factory=lambda: _process.tls)   # secure mode: mTLS, client only
    usrpwd: UserPassword | None = field(default_factory=lambda: _process.usrpwd)
    acl: dict | None = None            # a router's ``access_control`` table (sbd security acl)


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    if cfg.mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be peer, client or router, got {cfg.mode!r}")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    if cfg.mode != "client":
        conf.insert_json5("scouting/gossip/enabled", json.dumps(cfg.gossip))
    # a state stream (DROP) waits up to 10 ms for room in a full queue before it drops (Zenoh's default is
    # 1 ms, which loses poses whenever a loaded 2-core machine is slow to drain the queue for a moment)
    conf.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop", "10000")
    connect, listen = cfg.connect, cfg.listen
    if cfg.tls is not None:
        if cfg.mode == "peer":
            raise ValueError(PEER_REFUSED)
        connect, listen = tls_endpoints(connect, "connect"), tls_endpoints(listen, "listen")
        conf.insert_json5("transport/link/protocols", json.dumps(["tls"]))
        conf.insert_json5("transport/link/tls", json.dumps(_tls_table(cfg.tls, cfg.mode)))
    if cfg.usrpwd is not None:
        table = {"user": cfg.usrpwd.user, "password": cfg.usrpwd.password}
        if cfg.usrpwd.dictionary:
            table["dictionary_file"] = cfg.usrpwd.dictionary
        conf.insert_json5("transport/auth/usrpwd", json.dumps(table))
    if cfg.acl is not None:
        if cfg.mode != "router":
            raise ValueError("acl: access control is enforced by the router (mode router)")
        conf.insert_json5("access_control", json.dumps(cfg.acl))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    elif cfg.mode == "peer":
        # A peer needs an endpoint of its own so that gossip can introduce it to the others.
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    return conf


def tls_endpoints(endpoints: list[str], what: str) -> list[str]:
    """``tcp/H:P`` becomes ``tls/H:P`` (secure mode speaks TLS only); any other protocol is an error."""
    out = []
    for ep in endpoints:
        proto, sep, rest = ep.partition("/")
        if not sep or proto not in ("tcp", "tls"):
            raise ValueError(f"{what} endpoint {ep!r}: secure mode takes tls/HOST:PORT (or tcp/, made tls/)")
        out.append(f"tls/{rest}")
    return out


def _tls_table(tls: TlsConfig, mode: str) -> dict:
    """``transport/link/tls``: mutual TLS, the name check on, the same certificate both ways (a router
    listens with it and may connect to another router)."""
    table = {"root_ca_certificate": tls.ca, "enable_mtls": True, "verify_name_on_connect": tls.verify_name,
             "connect_certificate": tls.cert, "connect_private_key": tls.key}
    if mode != "client":
        table.update(listen_certificate=tls.cert, listen_private_key=tls.key)
    return table


def open_session(cfg: BusConfig, wait_s: float = 30.0) -> zenoh.Session:
    """Open a session. A client needs its router at open: retry (with a log line) for up to ``wait_s``."""
    deadline = time.monotonic() + wait_s
    delay = 0.1
    while True:
        try:
            return zenoh.open(zenoh_config(cfg))
        except zenoh.ZError as exc:
            if cfg.mode != "client" or time.monotonic() + delay > deadline:
                raise ConnectionError(f"cannot open a Zenoh {cfg.mode} session ({', '.join(cfg.connect)}): "
                                      f"{str(exc).split(' at ')[0]}") from None
            log.warning("no router at %s yet; retrying in %.1f s", ", ".join(cfg.connect), delay)
            time.sleep(delay)
            delay = min(delay * 2, 1.0)


class LocalRoutes:
    """The subscriptions of one session whose messages a loop of this process takes (``Bus.handoff``: the
    services of ``sbd pack --loop shared``), and the session's publishers: a put hands its bytes to the matching
    ones itself. Zenoh would do the same for a subscriber of the same session, at ~20–100 µs a message here
    (its sample, its callback, and validating again what this process validated when it packed); those
    subscriptions hear only remote puts (``Locality.REMOTE``), and the routes bring them the local ones. The
    buses of one session are all handed off or none (``serve_together`` sets every view's): a publisher of a
    handed-off bus sends Zenoh nothing for its own session, so an ordinary subscriber there would miss it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: list[tuple[zenoh.KeyExpr, Callable[[str, bytes], None]]] = []
        self._pubs: list[Publisher] = []

    def add_subscriber(self, key: str, deliver: Callable[[str, bytes], None]) -> "_LocalRoute":
        with self._lock:
            self._subs.append((zenoh.KeyExpr(key), deliver))
            self._refresh()
        return _LocalRoute(self, deliver)

    def add_publisher(self, pub: "Publisher") -> None:
        with self._lock:
            self._pubs.append(pub)
            self._refresh()

    def remove(self, entity: object) -> None:
        with self._lock:
            self._subs = [(k, d) for k, d in self._subs if d is not entity]
            self._pubs = [p for p in self._pubs if p is not entity]
            self._refresh()

    def _refresh(self) -> None:
        for pub in self._pubs:  # a new tuple each time: a put reads either the old one or the new one, whole
            ke = zenoh.KeyExpr(pub.key)
            pub.local = tuple(d for k, d in self._subs if k.intersects(ke))


class _LocalRoute:
    """A subscription's entry in ``LocalRoutes``, undeclared with the subscription."""

    def __init__(self, routes: LocalRoutes, deliver: Callable[[str, bytes], None]) -> None:
        self._routes, self._deliver = routes, deliver

    def undeclare(self) -> None:
        self._routes.remove(self._deliver)


class Publisher:
    """Publishes validated MessagePack maps on one key with its channel's QoS."""

    put: Callable[[dict], None]  # validate, pack and publish one map (``MessageError`` naming a bad field)

    def __init__(self, session: zenoh.Session, channel: str, key: str, routes: LocalRoutes | None = None,
                 routed: bool = False) -> None:
        """``routed``: this session's subscribers are all handed off (``LocalRoutes``), so Zenoh carries a put
        only to other sessions, and only while one of them subscribes (an unheard put still costs ~20–50 µs)."""
        self.channel = channel
        self.key = key
        self.rate = RateMeter()
        self.local: tuple[Callable[[str, bytes], None], ...] = ()  # this session's loop subscribers (LocalRoutes)
        self.remote = True  # whether Zenoh is given the put (routed: whether another session subscribes)
        self._routes = routes
        qos = QOS.get(channel, {})
        self._listener = None
        if routed:
            self._pub = session.declare_publisher(key, encoding=ENCODING, allowed_destination=zenoh.Locality.REMOTE,
                                                  **qos)
            self._listener = self._pub.declare_matching_listener(
                zenoh.handlers.Callback(self._on_matching, indirect=False))
            self.remote = bool(self._pub.matching_status.matching)
        else:
            self._pub = session.declare_publisher(key, encoding=ENCODING, **qos)
        # put runs per message, often on a Zenoh thread where every lookup counts: a closure with everything
        # bound once, set on the instance (no method lookup, no attribute loads), validate-and-pack in one frame
        zput, encode, meter = self._pub.put, messages.encoder(channel), self.rate
        self._encode = encode  # the channel's validate-and-pack, for raw puts of a checked payload
        pub = self

        def put(msg: dict) -> None:
            data = encode(msg)
            if pub.remote:
                zput(data)
            for deliver in pub.local:
                deliver(key, data)
            meter.count += 1
        self.put = put
        if routes is not None:
            routes.add_publisher(self)

    def _on_matching(self, status: Any) -> None:
        self.remote = bool(status.matching)

    @property
    def matched(self) -> bool:
        """Whether anyone subscribes now (wait on this in tests instead of sleeping)."""
        return bool(self.local) or bool(self._pub.matching_status.matching)

    def undeclare(self) -> None:
        if self._routes is not None:
            self._routes.remove(self)
        if self._listener is not None:
            self._listener.undeclare()
        self._pub.undeclare()


class Latest:
    """The newest valid message on a key, with its receive time (``time.monotonic()``)."""

    __slots__ = ("msg", "received", "key", "count")

    def __init__(self) -> None:
        self.msg: dict | None = None
        self.received = -float("inf")
        self.key = ""
        self.count = 0

    def update(self, key: str, msg: dict) -> None:
        self.msg, self.key, self.received = msg, key, time.monotonic()
        self.count += 1

    def fresh(self, max_age_s: float) -> dict | None:
        """The message if it arrived less than ``max_age_s`` ago, else None (stale inputs are never used)."""
        if self.msg is not None and time.monotonic() - self.received <= max_age_s:
            return self.msg
        return None


class Bus:
    """One Zenoh session, the keys of one sbd session, and the bookkeeping every service reports."""

    def __init__(self, config: BusConfig) -> None:
        self._start(config, open_session(config), owner=True, routes=LocalRoutes())

    def _start(self, config: BusConfig, session: zenoh.Session, owner: bool, routes: LocalRoutes) -> None:
        self.config = config
        self.routes = routes  # shared by the views of one session
        self.keys = Keys(config.session)
        self.session = session
        self._owner = owner  # closing the bus closes the session
        self.rejected: Counter[str] = Counter()
        self.errors = 0
        self.received: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._warn = RateLimitedLog(log)
        self._entities: list[Any] = []
        self._closed = False
        # set before subscribing: valid messages go to handoff(callback, key, msg), which runs the callback on
        # its own thread (common.service.serve_together) instead of Zenoh's
        self.handoff: Callable[[Callable[[str, dict], None], str, dict], None] | None = None

    def view(self) -> "Bus":
        """Another bus on this one's Zenoh session, with entities and counters of its own: each service of a
        process that runs several (``sbd pack``) has one, so its status counts its own messages and its way out
        undeclares only what it declared. Closing a view undeclares its entities and leaves the session open."""
        view = object.__new__(Bus)
        view._start(self.config, self.session, owner=False, routes=self.routes)
        return view

    # -- publish -----------------------------------------------------------------------------------------
    def publisher(self, channel: str, *ids: str) -> Publisher:
        pub = Publisher(self.session, channel, self.keys.channel_key(channel, *ids), self.routes,
                        routed=self.handoff is not None)
        self._entities.append(pub)
        return pub

    # -- subscribe ---------------------------------------------------------------------------------------
    def subscribe(self, channel: str, callback: Callable[[str, dict], None], *ids: str) -> Any:
        """Subscribe to ``channel`` (ids may be ``*``); ``callback(key, msg)`` gets only valid messages.
        Invalid ones are counted in ``rejected[key]`` and logged at most once a second per key."""
        key = self.keys.channel_key(channel, *ids, wildcards=True)
        exact = "*" not in key  # then every sample's key is this one: no conversion per message
        # everything the per-message path uses is a local of the closure (it runs cold, on Zenoh's threads)
        decode, message_error, reject, error = messages.decoder(channel), messages.MessageError, self.reject, self.error
        handoff = self.handoff

        def on_sample(sample: zenoh.Sample) -> None:
            sample_key = key if exact else str(sample.key_expr)
            try:
                msg = decode(sample.payload.to_bytes())
            except message_error as exc:
                reject(sample_key, str(exc))
                return
            except Exception as exc:  # never raise into Zenoh's thread
                reject(sample_key, f"undecodable: {exc!r}")
                return
            if handoff is not None:
                handoff(callback, sample_key, msg)
                return
            try:
                callback(sample_key, msg)
            except Exception as exc:
                error(f"handler for {sample_key}", exc)

        if handoff is None:
            sub = self.session.declare_subscriber(key, on_sample)
            self._entities.append(sub)
            return sub
        # Handed off, a message is only queued: that is short enough for Zenoh's own thread (indirect=False,
        # docs/ZENOH.md §3). A put of this session comes by LocalRoutes instead, in the publisher's thread: its
        # bytes were packed from a map this process validated, so they are only unpacked (a copy of their own).
        unpack = messages.unpack

        def on_local(sample_key: str, data: bytes) -> None:
            handoff(callback, sample_key, unpack(data))

        sub = self.session.declare_subscriber(key, zenoh.handlers.Callback(on_sample, indirect=False),
                                              allowed_origin=zenoh.Locality.REMOTE)
        self._entities.append(sub)
        self._entities.append(self.routes.add_subscriber(key, on_local))
        return sub

    def latest(self, channel: str, *ids: str) -> Latest:
        """A ``Latest`` kept up to date by a subscription to ``channel``/``ids``."""
        holder = Latest()
        self.subscribe(channel, holder.update, *ids)
        return holder

    def reject(self, key: str, reason: str) -> None:
        with self._lock:
            self.rejected[key] += 1
        self._warn.warning(key, f"dropped a message on {key}: {reason}")

    def error(self, where: str, exc: BaseException) -> None:
        with self._lock:
            self.errors += 1
        self._warn.warning(where, f"error in {where}: {exc!r}")

    # -- queries -----------------------------------------------------------------------------------------
    def queryable(self, key: str, handler: Callable[[dict], dict]) -> Any:
        """Answer queries on ``key``: ``handler(request) -> reply``; an exception → ``reply_err({error})``.
        A request over ``messages.query_limit(key)`` is refused as a message would be dropped (counted in
        ``rejected[key]``); a reply over it is an error reply (counted in ``errors``)."""
        limit = messages.query_limit(key)

        def on_query(query: zenoh.Query) -> None:
            with query:
                try:
                    payload = query.payload.to_bytes() if query.payload is not None else b""
                    try:
                        request = messages.unpack(payload, limit) if payload else {}
                        if not isinstance(request, dict):
                            raise messages.MessageError("<payload>", "request must be a map")
                    except messages.MessageError as exc:
                        self.reject(key, f"request: {exc}")
                        raise
                    data = messages.pack(handler(request))
                    if len(data) > limit:
                        raise RuntimeError(f"reply of {len(data)} bytes is over the "
                                           f"{messages.size_text(limit)} limit of {key}")
                    # on our own key, so that a wildcard query (srv/*/*/status) tells who answered
                    query.reply(key, data, encoding=ENCODING)
                except Exception as exc:
                    if not isinstance(exc, (ValueError, KeyError)):
                        self.error(f"queryable {key}", exc)
                    query.reply_err(messages.pack({"error": str(exc) or type(exc).__name__}),
                                    encoding=ENCODING)

        q = self.session.declare_queryable(key, on_query)
        self._entities.append(q)
        return q

    def query(self, selector: str, request: dict | None = None, timeout: float = 2.0) -> list[tuple[str, dict]]:
        """All replies to a query as ``(key, map)``; an error reply is ``(key, {"error": ...})``. A request over
        ``messages.query_limit(selector)`` raises ``MessageError`` unsent; a reply over it is an error reply."""
        limit = messages.query_limit(selector)
        payload = messages.pack(request) if request is not None else None
        if payload is not None and len(payload) > limit:
            raise messages.MessageError("<payload>", f"request of {len(payload)} bytes is over the "
                                        f"{messages.size_text(limit)} limit of {selector}")
        out = []
        for reply in self.session.get(selector, payload=payload, timeout=timeout):
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), _unpack_reply(reply.ok.payload.to_bytes(), limit)))
            else:
                err = _unpack_reply(reply.err.payload.to_bytes(), limit)
                out.append(("", err if "error" in err else {"error": str(err)}))
        return out

    def call(self, selector: str, request: dict | None = None, timeout: float = 2.0) -> dict:
        """One query that must be answered: the first reply, or ``RuntimeError`` with the service's error."""
        replies = self.query(selector, request, timeout)
        if not replies:
            raise RuntimeError(f"no service answers {selector}")
        key, reply = replies[0]
        if not key:
            raise RuntimeError(f"{selector}: {reply['error']}")
        return reply

    # -- liveliness --------------------------------------------------------------------------------------
    def alive_token(self, service: str, instance: str) -> Any:
        token = self.session.liveliness().declare_token(self.keys.alive(service, instance))
        self._entities.append(token)
        return token

    def alive(self, timeout: float = 1.0) -> list[tuple[str, str]]:
        """``(service, id)`` of every live service of the session, from liveliness tokens."""
        out = []
        for reply in self.session.liveliness().get(self.keys.all_alive(), timeout=timeout):
            if reply.ok is not None:
                parts = str(reply.ok.key_expr).split("/")
                out.append((parts[-2], parts[-1]))
        return sorted(set(out))

    def watch_alive(self, callback: Callable[[str, str, bool], None]) -> Any:
        """``callback(service, id, present)`` for every token that appears or disappears (history included)."""

        def on_sample(sample: zenoh.Sample) -> None:
            parts = str(sample.key_expr).split("/")
            try:
                callback(parts[-2], parts[-1], sample.kind == zenoh.SampleKind.PUT)
            except Exception as exc:
                self.error("liveliness watcher", exc)

        sub = self.session.liveliness().declare_subscriber(self.keys.all_alive(), on_sample, history=True)
        self._entities.append(sub)
        return sub

    def counters(self) -> dict:
        with self._lock:
            return {"rejected": dict(self.rejected), "errors": self.errors}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except Exception:
                pass
        if self._owner:
            self.session.close()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _unpack_reply(data: bytes, limit: int) -> dict:
    try:
        value = messages.unpack(data, limit)
    except messages.MessageError as exc:
        return {"error": str(exc)}
    return value if isinstance(value, dict) else {"error": f"reply is not a map: {value!r}"}
