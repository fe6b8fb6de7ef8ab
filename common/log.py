"""Logging set-up and rate-limited warnings (a bad message is logged at most once a second per key,
docs/WIRE.md §2.2)."""
from __future__ import annotations

import logging
import sys
import threading
import time


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(stream=sys.stderr, level=level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def get_logger(name: str) -> logging.Logger:
    return logging.getLogger(name)


class RateLimitedLog:
    """Logs a message per key at most once per ``interval_s``; counts what it suppressed."""

    def __init__(self, logger: logging.Logger, interval_s: float = 1.0) -> None:
        self.logger = logger
        self.interval_s = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._lock = threading.Lock()

    def warning(self, key: str, message: str) -> bool:
        """Log ``message`` unless ``key`` was logged less than ``interval_s`` ago; True if it was logged."""
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(key, -1e18) < self.interval_s:
                self._suppressed[key] = self._suppressed.get(key, 0) + 1
                return False
            self._last[key] = now
            suppressed = self._suppressed.pop(key, 0)
        extra = f" ({suppressed} more suppressed)" if suppressed else ""
        self.logger.warning("%s%s", message, extra)
        return True
