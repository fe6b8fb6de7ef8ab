"""Test helpers: real service processes, real Zenoh sessions on loopback, and waits on events."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

from common import messages, timing
from common.bus import Bus, BusConfig
from sbd.procs import free_port

REPO = Path(__file__).resolve().parent.parent


def wait_for(predicate: Callable[[], Any], timeout: float = 5.0, what: str = "condition",
             interval: float = 0.01) -> Any:
    """``common.timing.wait_for`` that fails the test: AssertionError naming ``what`` on timeout."""
    try:
        return timing.wait_for(predicate, timeout, what, interval)
    except TimeoutError as exc:
        raise AssertionError(str(exc)) from None


class ServiceProcess:
    """``sbd <argv>`` in a child process, its output in a log file (shown when a test fails)."""

    def __init__(self, argv: list[str], env: dict | None = None) -> None:
        self.argv = argv
        self._terminated = False
        self._log = tempfile.NamedTemporaryFile("w+", prefix="sbd-test-", suffix=".log", delete=False)
        self.proc = subprocess.Popen([sys.executable, "-m", "sbd", *argv], stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, cwd=REPO,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        return Path(self._log.name).read_text(errors="replace")

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def terminate(self) -> None:
        """SIGTERM once, without waiting (``stop`` waits): several processes told at once exit side by side. Never
        twice: a second SIGTERM would interrupt the cleanup the first one started."""
        if self.proc.poll() is None and not self._terminated:
            self._terminated = True
            self.proc.send_signal(signal.SIGTERM)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


class Collector:
    """Collects the valid messages of one subscription; ``wait(n)`` blocks until n have arrived."""

    def __init__(self) -> None:
        self.items: list[tuple[float, str, dict]] = []
        self._cond = threading.Condition()

    def __call__(self, key: str, msg: dict) -> None:
        with self._cond:
            self.items.append((time.monotonic(), key, msg))
            self._cond.notify_all()

    @property
    def messages(self) -> list[dict]:
        with self._cond:
            return [m for _, _, m in self.items]

    def wait(self, n: int = 1, timeout: float = 5.0, where: Callable[[dict], bool] | None = None) -> list[dict]:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                got = [m for _, _, m in self.items if where is None or where(m)]
                if len(got) >= n:
                    return got
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"got {len(got)} of {n} messages in {timeout} s")
                self._cond.wait(left)

    def clear(self) -> None:
        with self._cond:
            self.items.clear()


def peer_bus(endpoints: list[str], session: str = "default") -> Bus:
    return Bus(BusConfig(session=session, mode="peer", connect=endpoints))


def put_raw(bus: Bus, key: str, data: bytes) -> None:
    """Publish raw bytes (for hostile-input tests), bypassing the layer's validation."""
    bus.session.put(key, data)


def wait_status(bus: Bus, service: str, instance: str, timeout: float = 10.0) -> dict:
    """Wait until the service answers its status query; returns the reply."""
    key = bus.keys.srv(service, instance, "status")

    def ask():
        replies = bus.query(key, timeout=0.5)
        return replies[0][1] if replies and replies[0][0] else None

    return wait_for(ask, timeout, f"status of {service}/{instance}")


def set_mode(bus: Bus, mode_pub: Any, mode: str, service: str = "device", instance: str = "robot1",
             timeout: float = 5.0) -> dict:
    """Say ``mode`` on ``mode_pub`` (a ``mode`` publisher) until ``service``/``instance``'s status is in it, as
    a mode owner republishes it (docs/WIRE.md §7: a first put can go before the publisher is matched); returns
    that status. A wheeled base drives only outside ``idle`` (docs/SECURITY.md §6): put it in ``play`` first."""

    def entered() -> dict | None:
        mode_pub.put({"t": time.time(), "mode": mode})
        status = wait_status(bus, service, instance)
        return status if status["mode"] == mode else None

    return wait_for(entered, timeout, f"{service}/{instance} in mode {mode}", interval=0.05)


def enter_mode(service: Any, mode: str) -> None:
    """Put a service that is not served in ``mode`` the way its loop does before a tick when a mode message
    came (``Service._apply_mode``: ``on_mode`` runs), for tests that call its handlers directly."""
    service._pending_mode = mode
    service._apply_mode()


def run_device_loop(device: Any, until: float, start: float = 0.0, wall: float = 1000.0) -> list[float]:
    """A ``DeviceService``'s loop on a controlled clock from monotonic ``start`` to ``until``: a tick every
    period, and one at each deadline the base asked to be woken at (what its timer does); wall time is ``wall``
    + monotonic. Returns the tick times."""
    times, mono = [], start
    while mono <= until:
        device.tick_at(wall + mono, mono)
        times.append(mono)
        nxt = round(mono + device.loop.period, 9)
        woken = device.deadline_wake.scheduled
        mono = woken if woken is not None and mono < woken < nxt else nxt
    return times


__all__ = ["wait_for", "ServiceProcess", "Collector", "peer_bus", "put_raw", "wait_status", "free_port",
           "messages", "set_mode", "enter_mode", "run_device_loop"]


def read_frames(path: str | Path) -> list:
    """Every frame of a video file, in order (the trackers' own capture opens it)."""
    from services.tracker.camera import open_capture

    cap = open_capture(str(path))
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    cap.release()
    return frames
