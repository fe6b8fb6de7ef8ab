"""``serve_together``: several services on one thread (``sbd pack --loop shared``), on real Zenoh peers on
loopback: their ticks and their handlers run on that thread, messages between them and from outside arrive,
failures and stops end the group cleanly."""
import logging
import threading
import time

import pytest

from common.bus import Bus, BusConfig
from common.config import CommonOptions, parse
from common.service import Service, serve_together
from sbd import pack
from support import free_port, wait_for, wait_status


class Source(Service):
    """Publishes a pose on each of its 40 Hz ticks."""

    name = "source"

    def __init__(self, rate_hz: float = 40.0) -> None:
        self.rate_hz = rate_hz
        super().__init__(parse(CommonOptions, []))
        self.threads: set[int] = set()

    def setup(self) -> None:
        self.pub = self.publisher("pose", "person1")

    def tick(self, now: float) -> None:
        self.threads.add(threading.get_ident())
        self.pub.put({"t": now, "x": 1.0, "y": 0.0, "theta": 0.0})


class Sink(Service):
    """Hears every pose and ticks when one wakes it (its own timer is 5 s away)."""

    name = "sink"
    rate_hz = 0.2

    def __init__(self, fail_setup: bool = False) -> None:
        super().__init__(parse(CommonOptions, []))
        self.fail_setup = fail_setup
        self.heard: list[tuple[int, str]] = []
        self.ticks: list[int] = []
        self.torn_down = False

    def setup(self) -> None:
        if self.fail_setup:
            raise RuntimeError("no such port")
        self.bus.subscribe("pose", self.on_pose, "*")

    def on_pose(self, key: str, msg: dict) -> None:
        self.heard.append((threading.get_ident(), key))
        self.wake.set()
        if msg["x"] < 0:
            raise ValueError("a pose this handler refuses")

    def tick(self, now: float) -> None:
        self.ticks.append(threading.get_ident())

    def teardown(self) -> None:
        self.torn_down = True


class Together:
    """``serve_together`` on its own thread, on views of one peer bus that listens on a free port."""

    def __init__(self, *services: Service) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.bus = Bus(BusConfig(mode="peer", listen=[self.endpoint]))
        self.views = [self.bus.view() for _ in services]
        self.stops = [threading.Event() for _ in services]
        self.failures: dict | None = None
        self.thread = threading.Thread(target=self._run, args=(services,), daemon=True)
        self.thread.start()

    def _run(self, services) -> None:
        self.failures = serve_together(services, self.views, self.stops)

    def close(self) -> None:
        self.stops[0].set()
        self.thread.join(5)
        self.bus.close()
        assert not self.thread.is_alive(), "serve_together still running 5 s after a stop was set"


def test_ticks_and_handlers_of_services_together_run_on_one_thread(buses):
    source, sink = Source(), Sink()
    group = Together(source, sink)
    try:
        outside = buses([group.endpoint])
        wire = []
        outside.subscribe("pose", lambda key, msg: wire.append(key), "person1")
        # the source's poses reach the sink in the process, and each wakes the sink's tick
        wait_for(lambda: len(sink.heard) >= 10 and len(sink.ticks) >= 5, 5, "poses heard and woken ticks")
        wait_for(lambda: len(wire) >= 3, 5, "the source's poses on the wire too")
        remote = outside.publisher("pose", "person2")
        wait_for(lambda: remote.matched, 5, "the sink subscribed")
        remote.put({"t": time.time(), "x": 2.0, "y": 0.0, "theta": 0.0})
        wait_for(lambda: any(key.endswith("/person2") for _, key in sink.heard), 5, "the outside pose handled")
        loop = {group.thread.ident}
        assert source.threads == loop and set(sink.ticks) == loop and {t for t, _ in sink.heard} == loop
        # a handler that raises is its own service's error, and the loop runs on
        remote.put({"t": time.time(), "x": -1.0, "y": 0.0, "theta": 0.0})
        status = wait_for(lambda: (s := wait_status(outside, "sink", "sink"))["errors"] >= 1 and s, 5,
                          "the handler's error counted")
        assert status["errors"] == 1 and wait_status(outside, "source", "source")["errors"] == 0
        heard = len(sink.heard)
        wait_for(lambda: len(sink.heard) > heard + 5, 5, "poses still handled after the error")
    finally:
        group.close()
    assert group.failures == {} and sink.torn_down
    assert all(stop.is_set() for stop in group.stops)
    assert all(view._entities == [] for view in group.views)  # each left nothing declared


def test_a_message_inside_the_group_comes_once_and_zenoh_carries_it_only_when_heard_outside(buses):
    """A put reaches the group's own subscriber by the session's local routes, once (Zenoh does not deliver it a
    second time); Zenoh is given it only while another session subscribes, and is again once that one leaves."""
    source, sink = Source(), Sink()
    times: list[float] = []
    sink.on_pose = lambda key, msg: (times.append(msg["t"]), Sink.on_pose(sink, key, msg))
    group = Together(source, sink)
    try:
        wait_for(lambda: len(times) >= 20, 5, "poses heard in the group")
        assert len(times) == len(set(times)), "a pose was delivered twice"
        assert source.pub.local and source.pub.remote is False  # nobody outside: Zenoh is not given the put
        outside = buses([group.endpoint])
        wire: list[float] = []
        sub = outside.subscribe("pose", lambda key, msg: wire.append(msg["t"]), "person1")
        wait_for(lambda: source.pub.remote, 5, "the source to see the outside subscriber")
        wait_for(lambda: len(wire) >= 5, 5, "poses on the wire")
        sub.undeclare()
        wait_for(lambda: not source.pub.remote, 5, "the source to see it leave")
        heard = len(times)
        wait_for(lambda: len(times) >= heard + 10, 5, "poses still heard in the group")
        assert len(times) == len(set(times)) and set(wire) <= set(times)
    finally:
        group.close()
    assert group.failures == {}
    assert source.pub.local == ()  # the routes forget a subscription undeclared with its service


def test_a_failing_setup_ends_the_group_and_tears_down_those_begun(buses):
    source, sink = Source(), Sink(fail_setup=True)
    group = Together(source, sink)
    group.thread.join(5)
    try:
        assert not group.thread.is_alive()
        assert list(group.failures) == [sink] and "no such port" in str(group.failures[sink])
        assert all(view._entities == [] for view in group.views) and all(s.is_set() for s in group.stops)
    finally:
        group.close()


class Quitter(Service):
    """Stops itself on its third tick."""

    name = "quitter"
    rate_hz = 50.0

    def __init__(self) -> None:
        super().__init__(parse(CommonOptions, []))

    def tick(self, now: float) -> None:
        if self.loop.ticks >= 2:
            self.stop()


@pytest.mark.parametrize("loop", pack.LOOPS)
def test_a_service_that_stops_itself_ends_the_pack_and_says_so(loop, caplog):
    options = pack.PackOptions(mode="peer", listen=[f"tcp/127.0.0.1:{free_port()}"], loop=loop)
    sink = Sink()
    with caplog.at_level(logging.ERROR, logger="sbd.pack"):
        assert pack.run(options, [Quitter(), sink]) == 1
    assert "quitter/quitter ended by itself" in caplog.text and sink.torn_down


class SlowSetup(Sink):
    """Takes half a second to set up (a matcher loading its datasets)."""

    name = "slow"

    def setup(self) -> None:
        time.sleep(0.5)  # the point of the test: a set-up that takes time
        super().setup()


def test_a_slow_set_up_of_one_is_no_backlog_of_missed_ticks_for_another(buses):
    source = Source(rate_hz=5.0)  # a 200 ms period: a tick missed here would need a 200 ms stall of the machine
    group = Together(source, SlowSetup())
    try:
        wait_for(lambda: source.loop.ticks >= 3, 5, "three ticks after the set-up")
        assert source.loop.missed == 0
    finally:
        group.close()


def test_loops_of_one_rate_are_spread_over_their_period():
    """Three 20 Hz sources in one group tick a third of a period apart (their schedules, not measured times),
    so that their ticks do not fall due together on the one thread; a loop of another rate keeps its own."""
    sources = [Source(rate_hz=20.0) for _ in range(3)]
    sink = Sink()
    group = Together(*sources, sink)
    try:
        wait_for(lambda: all(s.loop.ticks >= 3 for s in sources), 5, "every source ticking")
        period = sources[0].loop.period
        phases = sorted((s.loop._next - sources[0].loop._next) % period for s in sources)
        assert phases == pytest.approx([0.0, period / 3, 2 * period / 3], abs=1e-3)  # restarts µs apart
    finally:
        group.close()
    assert group.failures == {}
