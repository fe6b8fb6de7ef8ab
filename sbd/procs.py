"""Child ``sbd`` processes: start one, stop a group cleanly (SIGTERM, then SIGKILL after a grace period)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import IO, Callable


def start_sbd(argv: list[str], out: IO | int | None = subprocess.PIPE) -> subprocess.Popen:
    """``sbd <argv>`` as a child in its own session (a Ctrl-C at the terminal reaches only the parent,
    which then stops the children in order)."""
    return subprocess.Popen([sys.executable, "-m", "sbd", *argv], stdin=subprocess.DEVNULL, stdout=out,
                            stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                            start_new_session=True)


def terminate(procs: list[subprocess.Popen], grace_s: float = 5.0,
              on_kill: Callable[[subprocess.Popen], None] | None = None) -> None:
    """SIGTERM every running process, wait up to ``grace_s`` for all, SIGKILL the ones left."""
    running = [p for p in procs if p.poll() is None]
    for p in running:
        p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in running:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if on_kill:
                on_kill(p)
            p.kill()
            p.wait()
