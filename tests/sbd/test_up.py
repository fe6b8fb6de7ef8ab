"""``sbd up`` runs a compose graph as local processes and supervises it."""
import signal
import subprocess
import sys
import textwrap
import threading

import pytest

from common.bus import Bus, BusConfig
from support import REPO, free_port, wait_for

pytestmark = pytest.mark.slow  # spawns processes


def write_compose(tmp_path, services: str):
    f = tmp_path / "compose.yaml"
    f.write_text("services:\n  router:\n    command: sbd router --listen tcp/0.0.0.0:7447\n"
                 + textwrap.indent(textwrap.dedent(services), "  "))
    return f


class Up:
    """``sbd up`` as a child process with its output collected line by line."""

    def __init__(self, *args: str) -> None:
        self.port = free_port()
        self.router = f"tcp/127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([sys.executable, "-m", "sbd", "up", "--port", str(self.port), *args],
                                     cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def text(self) -> str:
        return "\n".join(self.lines)

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def alive_ids(router: str) -> set:
    with Bus(BusConfig(mode="client", connect=[router])) as bus:
        return {i for _, i in bus.alive(timeout=0.5)}


def test_up_starts_prefixes_and_stops_cleanly(tmp_path):
    f = write_compose(tmp_path, """
        r1:
          command: sbd run device --driver sim-create --robot r1 --mode client --connect tcp/router:7447
        r2:
          profiles: [sim]
          command: sbd run device --driver sim-create --robot r2
        hw:
          profiles: [hardware]
          command: sbd run device --driver sim-create --robot hw
    """)
    up = Up("--file", str(f), "--profile", "sim")
    try:
        wait_for(lambda: alive_ids(up.router) == {"r1", "r2"}, 30, "r1 and r2 alive (and not hw)")
        assert any(line.startswith("[r1] ") for line in up.lines)
        up.proc.send_signal(signal.SIGINT)
        assert up.proc.wait(15) == 0
        assert "[r2]" in up.text() and "stopped" in up.text()
    finally:
        up.close()


def test_a_service_that_dies_stops_everything_with_an_error(tmp_path):
    f = write_compose(tmp_path, """
        good:
          command: sbd run device --driver sim-create --robot r1
        bad:
          command: sbd run device --driver sim-create --robot r2 --rate -1
    """)
    up = Up("--file", str(f))
    try:
        assert up.proc.wait(60) == 1
        assert "bad exited with code 2: stopping everything" in up.text()
        assert "'rate'" in up.text()
    finally:
        up.close()


def test_restart_policy_restarts_a_killed_service_with_backoff(tmp_path):
    f = write_compose(tmp_path, """
        robot:
          restart: on-failure
          command: sbd run device --driver sim-create --robot r1
    """)
    up = Up("--file", str(f))
    try:
        wait_for(lambda: "r1" in alive_ids(up.router), 30, "r1 alive")
        pid = int(next(l for l in up.lines if "started robot" in l).split("pid ")[1].split(")")[0])
        import os
        os.kill(pid, signal.SIGKILL)
        wait_for(lambda: any("robot exited with code -9; restart 1" in l for l in up.lines), 10, "restart notice")
        wait_for(lambda: sum("started robot" in l for l in up.lines) == 2, 10, "second start")
        wait_for(lambda: "r1" in alive_ids(up.router), 30, "r1 alive again")
        assert up.proc.poll() is None
    finally:
        up.proc.send_signal(signal.SIGTERM)
        up.proc.wait(15)
        up.close()


def gone(pid: int) -> bool:
    """The process has exited (a zombie not yet reaped by whoever inherited it counts as exited)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return any(line.startswith("State:") and "Z" in line.split()[1] for line in f)
    except FileNotFoundError:
        return True


def test_a_killed_up_leaves_no_service_running(tmp_path):
    """SIGKILL gives ``sbd up`` no chance to stop its children: they must end by themselves."""
    f = write_compose(tmp_path, """
        robot:
          command: sbd run device --driver sim-create --robot r1
    """)
    up = Up("--file", str(f))
    try:
        wait_for(lambda: "r1" in alive_ids(up.router), 30, "r1 alive")
        pids = [int(l.split("pid ")[1].split(")")[0]) for l in up.lines if "[up] started" in l]
        assert len(pids) == 2 and not any(gone(p) for p in pids)  # the router and the robot
        up.proc.kill()
        up.proc.wait()
        wait_for(lambda: all(gone(p) for p in pids), 10, "the router and the robot to exit")
    finally:
        up.close()


def test_dry_run_shows_local_commands():
    out = subprocess.run([sys.executable, "-m", "sbd", "up", "--dry-run", "--port", "7999", "--profile", "sim"],
                         cwd=REPO, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert "walker: sbd run tracker --source sim-walker" in out.stdout
    assert "--mode client --connect tcp/127.0.0.1:7999" in out.stdout
    assert "create:" not in out.stdout


def test_the_real_compose_sim_profile_starts_and_stops_cleanly(tmp_path):
    """``sbd up --profile sim`` on the repository's compose.yaml: every service comes up, Ctrl-C stops all."""
    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    proc = subprocess.Popen([sys.executable, "-m", "sbd", "up", "--profile", "sim", "--port", str(port),
                             "--http", "127.0.0.1:0"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        expected = {("tracker", "person"), ("tracker", "broom"), ("device", "robot1"), ("matcher", "robot1"),
                    ("kinematics", "robot1"), ("ui-buttons", "box"), ("dashboard", "dashboard")}

        def alive():
            with Bus(BusConfig(mode="client", connect=[router])) as bus:
                return set(bus.alive(timeout=0.5))

        wait_for(lambda: expected <= alive(), 40, f"{expected} alive")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0
        reader.join(5)
        assert not [line for line in lines if "Traceback" in line], "".join(lines)
        url = next(line.split(" at ")[1].strip() for line in lines if line.startswith("sbd up: dashboard at"))
        assert any(f"[dashboard] dashboard at {url}" in line for line in lines)  # the page sbd up announced
        assert (tmp_path / "data" / "robot1").is_dir()  # the matcher's data dir, relative to where up runs
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
