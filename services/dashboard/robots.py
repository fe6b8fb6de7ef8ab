"""Several robots in one session (docs/WIRE.md §10.1), as the dashboard shows them: each robot's mode, followed
as its own services follow it (the session-wide ``mode`` and ``mode/<robot>``, the newest change wins), and the
teaching boxes (ui-buttons instances) with the robot each teaches alone, if any. Pure: no Zenoh, time passed in.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

from common.service import ModeKeys

SESSION = "mode"  # the symbolic keys ModeKeys tells apart (the real ones differ only by the session's prefix)


def _scoped(robot: str) -> str:
    return f"mode/{robot}"


@dataclass(frozen=True)
class Box:
    """A teaching box: the ``device/<device>/button`` its ui-buttons follows, and the robot it teaches alone."""

    device: str
    robot: str | None  # None: every robot of the session (the session-wide keys)


class RobotModes:
    """The mode of every robot heard of (on ``mode/<robot>``, or named by a matcher or a box)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.session: str | None = None            # the newest session-wide mode
        self._keys: dict[str, ModeKeys] = {}        # robot -> which of its keys won, as its services decide
        self._modes: dict[str, str] = {}            # robot -> its mode, once it was heard on its own key

    def on_session(self, mode: str, now: float) -> None:
        with self._lock:
            self.session = mode
            for robot, keys in self._keys.items():
                if keys.heard(SESSION, mode, now):
                    self._modes[robot] = mode

    def on_robot(self, robot: str, mode: str, now: float) -> None:
        with self._lock:
            keys = self._keys.get(robot)
            if keys is None:  # a robot first heard on its own key: until now it was in the session's mode
                keys = self._keys[robot] = ModeKeys(SESSION, _scoped(robot), now, join_s=0.0)
                if self.session is not None:
                    keys.heard(SESSION, self.session, now)
            if keys.heard(_scoped(robot), mode, now):
                self._modes[robot] = mode

    def modes(self, robots: list[str] | tuple[str, ...] = ()) -> dict[str, str]:
        """Robot -> mode for ``robots`` and every robot heard on its own key (sorted by id)."""
        with self._lock:
            names = sorted(set(robots) | set(self._modes))
            return {r: self._modes.get(r, self.session or "idle") for r in names}


def boxes_from_status(replies: list[tuple[str, dict]]) -> list[Box]:
    """The boxes that ``srv/ui-buttons/*/status`` replies name (errors and malformed replies skipped)."""
    found = {}
    for key, reply in replies:
        device, robot = reply.get("device"), reply.get("robot")
        if key and isinstance(device, str) and device and (robot is None or isinstance(robot, str)):
            found[device] = Box(device, robot or None)
    return [found[d] for d in sorted(found)]
