"""Two real Zenoh peers on loopback (multicast off, free ports) through the common layer."""
import threading

import msgpack
import pytest

from common import messages
from common.bus import Bus, BusConfig
from support import Collector, free_port, wait_for
from test_messages import VALID

IDS = {"pose": ("person",), "joints": ("cat",), "points": ("demo",), "pixels": ("demo",), "mode": (), "ui/event": (),
       "target": ("robot1",), "cmd": ("robot1",), "action": ("robot1",), "state": ("robot1",),
       "device/button": ("box",), "device/led": ("box",)}


@pytest.fixture
def pair():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    a = Bus(BusConfig(session="t", mode="peer", listen=[endpoint]))
    b = Bus(BusConfig(session="t", mode="peer", connect=[endpoint]))
    yield a, b
    b.close()
    a.close()


def test_every_message_type_crosses(pair):
    a, b = pair
    collectors = {}
    for channel, ids in IDS.items():
        collectors[channel] = Collector()
        b.subscribe(channel, collectors[channel], *ids)
    for channel, ids in IDS.items():
        pub = a.publisher(channel, *ids)
        wait_for(lambda: pub.matched, what=f"a subscriber for {channel}")
        pub.put(VALID[channel])
    for channel, ids in IDS.items():
        (msg,) = collectors[channel].wait(1)
        assert msg == {k: (float(v) if type(v) is int else v) for k, v in VALID[channel].items()}
        assert collectors[channel].items[0][1] == a.keys.channel_key(channel, *ids)
    assert b.counters() == {"rejected": {}, "errors": 0}


def test_wildcard_subscription_sees_every_entity(pair):
    a, b = pair
    got = Collector()
    b.subscribe("pose", got, "*")
    for entity in ("person", "robot1"):
        pub = a.publisher("pose", entity)
        wait_for(lambda: pub.matched)
        pub.put(VALID["pose"])
    got.wait(2)
    assert sorted(k for _, k, _ in got.items) == ["sbd/t/pose/person", "sbd/t/pose/robot1"]


def test_bad_payloads_are_counted_per_key_and_never_reach_the_handler(pair):
    a, b = pair
    got = Collector()
    b.subscribe("pose", got, "*")
    good = a.publisher("pose", "ok")
    wait_for(lambda: good.matched)
    bad = [b"\xff\x00garbage", msgpack.packb({"t": 1.0, "x": "1", "y": 0, "theta": 0}), msgpack.packb([1]),
           b"\x00" * 70000]
    for data in bad:
        a.session.put("sbd/t/pose/bad", data)
    good.put(VALID["pose"])
    got.wait(1)
    wait_for(lambda: b.counters()["rejected"].get("sbd/t/pose/bad") == len(bad), what="4 rejections")
    assert [k for _, k, _ in got.items] == ["sbd/t/pose/ok"]


def test_an_exact_key_counts_its_bad_payloads_and_a_publisher_refuses_an_invalid_map(pair):
    a, b = pair
    got = Collector()
    b.subscribe("pose", got, "robot1")  # one key: the subscription without a key per message
    pub = a.publisher("pose", "robot1")
    wait_for(lambda: pub.matched)
    a.session.put("sbd/t/pose/robot1", b"\xff\x00garbage")
    a.session.put("sbd/t/pose/robot1", msgpack.packb({"t": 1.0, "x": 1.0, "y": 0.0}))
    bad = {"t": 1.0, "x": float("nan"), "y": 0.0, "theta": 0.0}
    with pytest.raises(messages.MessageError) as info:
        pub.put(bad)
    assert info.value.field == "x" and pub.rate.count == 0  # refused unsent, not counted as published
    pub.put({"t": 1, "x": 2, "y": 0.5, "theta": 0.0})  # ints: valid, sent as floats
    (msg,) = got.wait(1)
    assert msg == {"t": 1.0, "x": 2.0, "y": 0.5, "theta": 0.0} and type(msg["x"]) is float
    wait_for(lambda: b.counters()["rejected"].get("sbd/t/pose/robot1") == 2, what="2 rejections")
    assert pub.rate.count == 1 and [k for _, k, _ in got.items] == ["sbd/t/pose/robot1"]


def test_a_failing_handler_is_counted_not_raised(pair):
    a, b = pair
    calls = []

    def handler(key, msg):
        calls.append(msg)
        raise RuntimeError("boom")

    b.subscribe("mode", handler)
    pub = a.publisher("mode")
    wait_for(lambda: pub.matched)
    pub.put(VALID["mode"])
    pub.put(VALID["mode"])
    wait_for(lambda: b.counters()["errors"] == 2, what="two counted errors")
    assert len(calls) == 2


def test_queryable_replies_and_errors(pair):
    a, b = pair
    a.queryable("sbd/t/srv/x/1/echo", lambda req: {"you_said": req.get("word")})

    def fail(req):
        raise ValueError("no such dataset 'd9'")

    a.queryable("sbd/t/srv/x/1/fail", fail)
    wait_for(lambda: b.query("sbd/t/srv/x/1/echo", {"word": "hi"}, timeout=0.5), what="queryable")
    assert b.call("sbd/t/srv/x/1/echo", {"word": "hi"}) == {"you_said": "hi"}
    replies = b.query("sbd/t/srv/x/1/fail", {})
    assert replies == [("", {"error": "no such dataset 'd9'"})]
    with pytest.raises(RuntimeError, match="d9"):
        b.call("sbd/t/srv/x/1/fail")
    with pytest.raises(RuntimeError, match="no service"):
        b.call("sbd/t/srv/x/1/none", timeout=0.3)


def test_queries_keep_the_64_kib_limit_of_messages(pair):
    """A request over 64 KiB is refused (counted in ``rejected`` like a dropped message), a reply over it is an
    error reply (counted in ``errors``); only the dataset ops (export, import) carry up to 64 MiB."""
    a, b = pair
    a.queryable("sbd/t/srv/x/1/echo", lambda req: {"len": len(req.get("pad", ""))})
    a.queryable("sbd/t/srv/x/1/big", lambda req: {"pad": "x" * 70000})
    a.queryable("sbd/t/srv/x/1/import", lambda req: {"len": len(req.get("pad", ""))})
    wait_for(lambda: b.query("sbd/t/srv/x/1/echo", {}, timeout=0.5), what="queryable")
    with pytest.raises(messages.MessageError, match="64 KiB limit of sbd/t/srv/x/1/echo"):
        b.query("sbd/t/srv/x/1/echo", {"pad": "x" * 70000})  # refused unsent
    # a client that does not check: the queryable refuses it and counts it
    raw = msgpack.packb({"pad": "x" * 70000})
    (reply,) = list(b.session.get("sbd/t/srv/x/1/echo", payload=raw, timeout=2.0))
    assert reply.err is not None and b"64 KiB limit" in reply.err.payload.to_bytes()
    assert a.counters()["rejected"] == {"sbd/t/srv/x/1/echo": 1}
    with pytest.raises(RuntimeError, match="reply of .* bytes is over the 64 KiB limit"):
        b.call("sbd/t/srv/x/1/big")
    assert a.counters()["errors"] == 1
    assert b.call("sbd/t/srv/x/1/import", {"pad": "x" * 200_000}, timeout=5.0) == {"len": 200_000}


def test_liveliness_appears_and_disappears(pair):
    a, b = pair
    seen = []
    changed = threading.Event()
    b.watch_alive(lambda s, i, present: (seen.append((s, i, present)), changed.set()))
    token = a.alive_token("matcher", "robot1")
    wait_for(lambda: ("matcher", "robot1") in b.alive(timeout=0.5), what="token visible")
    wait_for(lambda: ("matcher", "robot1", True) in seen, what="PUT seen by the watcher")
    token.undeclare()
    wait_for(lambda: ("matcher", "robot1", False) in seen, what="DELETE seen by the watcher")
    assert ("matcher", "robot1") not in b.alive(timeout=0.5)


def test_a_view_counts_and_undeclares_its_own_and_leaves_the_session_open(pair):
    a, b = pair
    view, other = b.view(), b.view()
    got, seen = Collector(), Collector()
    view.subscribe("pose", got, "robot1")
    other.subscribe("pose", seen, "robot1")
    pub = a.publisher("pose", "robot1")
    wait_for(lambda: pub.matched)
    a.session.put("sbd/t/pose/robot1", b"\xff")  # rejected by both subscriptions, each counting on its own view
    wait_for(lambda: view.counters()["rejected"] and other.counters()["rejected"], what="both rejections")
    assert b.counters()["rejected"] == {} and view.counters()["rejected"] == {"sbd/t/pose/robot1": 1}
    view.close()  # its subscription goes, the session and the other view's stay
    pub.put({"t": 1.0, "x": 0.0, "y": 0.0, "theta": 0.0})
    seen.wait(1)
    assert got.items == [] and not b.session.is_closed()
