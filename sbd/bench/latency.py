"""``sbd bench latency [--seconds 20] [--json]``: pose → command latency through the matcher and kinematics,
beside a bare two-hop zenoh-python relay measured in the same run, on the same router, from the same poses.

The graph: a router, a simulated walker (``person``, 40 Hz), a matcher for ``robot1`` pre-trained on a few
minutes of synthetic demonstrations (``polite``, written into a temporary data directory before it starts),
kinematics and a simulated Create, every one an ``sbd run … --mode client --connect <router>`` process; the
bench publishes ``mode play`` (once a second, as a mode owner must) and measures ``time.time() − cause_t`` of
every ``cmd/robot1`` on its own client session (``cause_t``, docs/WIRE.md §4.3).

The baseline: two relay processes forward the same ``pose/person`` samples, raw bytes with no decoding,
``pose → relay1 → relay2 → bench`` through the same router — three passes through the router, as in the graph
(walker → matcher → kinematics → bench) — with the QoS of ``target`` and ``cmd``; the bench measures
``time.time() − t`` of the pose that comes back. Both paths run at the same time, so machine noise hits both.
The bench also takes the walker's poses directly (one pass through the router: the transport's floor).

A command whose ``cause_t`` was already seen answers a pose a second time (a matcher tick that no new pose
woke: a ``mode`` message, or the loop's fallback timer when a pose is late); the report counts these
``repeats``, gives the latency of first answers alone, and the share of the walker's poses that got a command.

The helpers here (training data, process CPU/memory, machine load) are shared with ``sbd bench scale``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections import defaultdict, deque
from contextlib import contextmanager
from pathlib import Path


from common import messages
from common.bus import QOS, Bus, BusConfig, open_session
from common.service import install_signal_handlers
from common.timing import percentiles_ms
from sbd import graph as specs
from sbd.procs import GraphError, Harness

RATE = 40.0              # Hz: the walker's and the matcher's rate (defaults of both services)
CHUNK_S = 120.0          # s per pre-written dataset (training arrives as several recordings; our choice)
MODE_PERIOD_S = 1.0      # s between mode messages (at least once a second, docs/WIRE.md §7; ui-buttons' period)
WARMUP_S = 1.0           # s of flowing commands discarded before measuring (routes, caches; our choice)
CLK_TCK = os.sysconf("SC_CLK_TCK")


# -- training data ---------------------------------------------------------------------------------------------
def write_training(data_dir: Path, minutes: float, seed: int, style: str = "polite") -> int:
    """``minutes`` of simulated ``style`` demonstrations (a SimWalker person and the scripted teacher), saved
    as planar datasets of at most ``CHUNK_S`` s each in ``data_dir``; returns the number of frames."""
    from services.matcher.datasets import Dataset, DatasetStore
    from services.tracker.sim_demonstrator import run_demonstration

    store = DatasetStore(data_dir)
    total_s = minutes * 60.0
    frames = 0
    now = time.time()
    k = 0
    while total_s - frames / RATE > 0.5 / RATE:
        chunk = min(CHUNK_S, total_s - frames / RATE)
        t, leader, robot = run_demonstration(style, duration=chunk, rate=RATE, seed=seed * 1000 + k)
        start = now - total_s + frames / RATE  # recorded back to back, ending now
        ds = Dataset(name="bench", kind="planar", rate=RATE, created=start, t=start + t, leader=leader,
                     follower=robot, meta={"source": "sbd bench", "style": style, "seed": seed * 1000 + k})
        store.save(ds, start + chunk)
        frames += len(t)
        k += 1
    return frames


# -- process and machine figures -------------------------------------------------------------------------------
def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process (all its threads), s; None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # fields 14 and 15 of proc(5)


def memory_mb(pid: int) -> dict[str, float]:
    """``{rss, hwm}``: resident set now and its peak (VmRSS, VmHWM), MB; NaN when the process is gone."""
    out = {"rss": float("nan"), "hwm": float("nan")}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(("VmRSS:", "VmHWM:")):
                    out["rss" if line.startswith("VmRSS") else "hwm"] = round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return out


def thread_switches(pid: int) -> tuple[int, int, int] | None:
    """``(threads, voluntary, involuntary)``: a process's threads and their context switches since they
    started, summed over its threads (``/proc/<pid>/task/*/status``); None when it is gone. A voluntary switch is
    a thread going to sleep (each wake-up ends one); an involuntary one is a thread preempted."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return None
    voluntary = involuntary = 0
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/status") as f:
                for line in f:
                    if line.startswith("voluntary_ctxt_switches:"):
                        voluntary += int(line.split()[1])
                    elif line.startswith("nonvoluntary_ctxt_switches:"):
                        involuntary += int(line.split()[1])
        except OSError:  # the thread ended meanwhile
            continue
    return len(tids), voluntary, involuntary


def machine_jiffies() -> tuple[int, int, int]:
    """(busy, total, stolen) jiffies of all cores since boot (/proc/stat): stolen is the time the hypervisor
    ran something else while this machine's cores wanted to run (it counts as busy)."""
    with open("/proc/stat") as f:
        values = [int(v) for v in f.readline().split()[1:]]
    idle = values[3] + (values[4] if len(values) > 4 else 0)  # idle + iowait
    total = sum(values[:8])  # guest time is already in user
    return total - idle, total, values[7] if len(values) > 7 else 0


def cpu_pressure_us() -> float:
    """Total µs during which some task waited for a CPU (Linux PSI, /proc/pressure/cpu); NaN without PSI."""
    try:
        with open("/proc/pressure/cpu") as f:
            return float(f.readline().rsplit("total=", 1)[1])
    except (OSError, IndexError, ValueError):
        return float("nan")


class CpuMeter:
    """CPU use of a set of processes and of the whole machine between ``start()`` and ``stop()``."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = pids

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._cpu0 = {n: cpu_seconds(p) for n, p in self.pids.items()}
        self._sw0 = {n: thread_switches(p) for n, p in self.pids.items()}
        self._m0 = machine_jiffies()
        self._psi0 = cpu_pressure_us()
        self._load0 = os.getloadavg()

    def stop(self) -> dict:
        """``{procs: {name: {cpu_pct, rss_mb, hwm_mb, threads, wakeups_per_s, preempted_per_s}}, machine:
        {...}}``; cpu_pct is % of one core; wakeups and preemptions are context switches of all its threads."""
        wall = time.monotonic() - self._t0
        m1 = machine_jiffies()
        procs = {}
        nan = float("nan")
        for name, pid in self.pids.items():
            c0, c1 = self._cpu0.get(name), cpu_seconds(pid)
            s0, s1 = self._sw0.get(name), thread_switches(pid)
            mem = memory_mb(pid)
            cpu = round(100.0 * (c1 - c0) / wall, 2) if c0 is not None and c1 is not None else nan
            procs[name] = {"cpu_pct": cpu, "rss_mb": mem["rss"], "hwm_mb": mem["hwm"],
                           "threads": s1[0] if s1 else nan,
                           "wakeups_per_s": round((s1[1] - s0[1]) / wall, 1) if s0 and s1 else nan,
                           "preempted_per_s": round((s1[2] - s0[2]) / wall, 1) if s0 and s1 else nan}
        busy, total, stolen = (m1[k] - self._m0[k] for k in range(3))
        cores = os.cpu_count() or 1
        busy_pct = round(100.0 * cores * busy / total, 1) if total > 0 else float("nan")
        stolen_pct = round(100.0 * cores * stolen / total, 1) if total > 0 else float("nan")
        stall = round((cpu_pressure_us() - self._psi0) / (wall * 1e4), 1)  # % of the run some task waited
        ours = round(sum(p["cpu_pct"] for p in procs.values() if math.isfinite(p["cpu_pct"])), 1)
        return {"procs": procs, "machine": {
            "cores": cores, "busy_pct": busy_pct, "ours_pct": ours,
            "others_pct": round(max(0.0, busy_pct - ours - stolen_pct), 1) if math.isfinite(busy_pct)
            else float("nan"),
            "stolen_pct": stolen_pct,
            "cpu_wait_pct": stall if math.isfinite(stall) else float("nan"),
            "loadavg_1m": [round(self._load0[0], 2), round(os.getloadavg()[0], 2)], "seconds": round(wall, 2)}}


def machine_line(m: dict) -> str:
    return (f"machine: {m['cores']} cores, busy {m['busy_pct']:.0f}% of {100 * m['cores']}% over the run "
            f"(this bench's processes {m['ours_pct']:.0f}%, others {m['others_pct']:.0f}%, stolen by the "
            f"hypervisor {m['stolen_pct']:.0f}%), some task waiting "
            f"for a CPU {m['cpu_wait_pct']:.0f}% of the time (PSI), load average (1 min) "
            f"{m['loadavg_1m'][0]:.1f} → {m['loadavg_1m'][1]:.1f}")


# -- latency samples -------------------------------------------------------------------------------------------
class LatencyTap:
    """Raw subscribers that take ``time.time() − msg[field]`` of every sample, by a label of its key. Samples
    count only while ``recording``; ``seen`` counts them always (to tell that a stream flows).

    A sample whose ``field`` value came before on the same label is a *repeat* (a command answering a pose that
    was already answered); ``first`` holds the latencies of the others only, ``causes`` the distinct values."""

    def __init__(self, session) -> None:
        self.session = session
        self.samples: dict[str, list[float]] = defaultdict(list)
        self.first: dict[str, list[float]] = defaultdict(list)
        self.repeats: dict[str, int] = defaultdict(int)
        self.causes: dict[str, int] = defaultdict(int)
        self.seen: dict[str, int] = defaultdict(int)
        self.recording = False
        self._last: dict[str, deque[float]] = defaultdict(lambda: deque(maxlen=64))  # answers come in order
        self._subs = []

    def tap(self, key_expr: str, field: str, label=lambda key: key) -> None:
        def on_sample(sample) -> None:
            now = time.time()  # first: what follows is the bench's own work
            try:
                t = messages.unpack(sample.payload.to_bytes()).get(field)
            except Exception:  # never raise into Zenoh's thread
                return
            if not isinstance(t, float):
                return  # e.g. a stop command (it has no cause)
            name = label(str(sample.key_expr))
            self.seen[name] += 1
            known = self._last[name]
            repeat = t in known
            if not repeat:
                known.append(t)
            if self.recording:
                self.samples[name].append(now - t)
                if repeat:
                    self.repeats[name] += 1
                else:
                    self.first[name].append(now - t)
                    self.causes[name] += 1

        self._subs.append(self.session.declare_subscriber(key_expr, on_sample))

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass


def stats(samples: list[float]) -> dict:
    return {**percentiles_ms(samples), "n": len(samples)}


def hold(seconds: float, what: str, graph: Harness, mode) -> None:
    """Let the graph run for ``seconds`` (the mode republished, the processes checked)."""
    end = time.monotonic() + seconds
    graph.wait_for(lambda: time.monotonic() >= end, seconds + 5, what, mode)


def measure_window(tap, graph: Harness, mode, seconds: float, progress) -> dict:
    """Record ``tap`` for ``seconds`` while metering the CPU of the graph's processes and this one; returns the
    meter's figures."""
    meter = CpuMeter({**graph.pids, "bench": os.getpid()})
    meter.start()
    tap.recording = True
    progress(f"  measuring for {seconds:g} s")
    hold(seconds, "the end of the run", graph, mode)
    tap.recording = False
    return meter.stop()


class ModeOwner:
    """Publishes ``mode`` at least once a second (the owner republishes latched state: docs/WIRE.md §7)."""

    def __init__(self, bus: Bus, mode: str) -> None:
        self.pub, self.mode, self.last = bus.publisher("mode"), mode, 0.0

    def __call__(self) -> None:
        if time.monotonic() - self.last >= MODE_PERIOD_S:
            self.pub.put({"t": time.time(), "mode": self.mode})
            self.last = time.monotonic()


def keep_logs(tmp: Path, exc: BaseException) -> None:
    print(f"sbd bench: {exc}; logs kept in {tmp / 'logs'}", file=sys.stderr)


@contextmanager
def bench_graph(prefix: str, session: str):
    """A temporary folder and a ``Harness`` logging there; ``held`` collects what must be closed (in reverse order) before
    the graph stops. The folder is removed afterwards, or kept with its logs when the run failed."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    graph = Harness(session, logs=tmp / "logs", out=None)
    held: list = []
    try:
        yield tmp, graph, held
    except BaseException as exc:
        keep_logs(tmp, exc)
        tmp = None
        raise
    finally:
        for thing in reversed(held):
            thing.close()
        graph.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


# -- the relay ---------------------------------------------------------------------------------------------
def relay(src: str, dst: str, channel: str, connect: list[str]) -> int:
    """Forward every sample of ``src`` to ``dst`` as it is (no decoding), with the QoS of ``channel``."""
    install_signal_handlers()
    session = open_session(BusConfig(mode="client", connect=connect))
    try:
        pub = session.declare_publisher(dst, **QOS[channel])
        session.declare_subscriber(src, lambda s: pub.put(s.payload.to_bytes()))
        threading.Event().wait()
    finally:
        session.close()
    return 0


# -- the benchmark -------------------------------------------------------------------------------------------
def measure(seconds: float, minutes_training: float = 2.0, seed: int = 1, session: str | None = None,
            progress=print) -> dict:
    session = session or f"bench-latency-{os.getpid()}"
    with bench_graph("sbd-bench-latency-", session) as (tmp, graph, held):
        frames = write_training(tmp / "data", minutes_training, seed)
        progress(f"  {frames} training frames ({minutes_training:g} min) written; starting the graph")
        graph.start(specs.router())
        bus = Bus(BusConfig(session=session, mode="client", connect=[graph.router]))
        held.append(bus)
        tap = LatencyTap(bus.session)
        held.append(tap)
        tap.tap(bus.keys.cmd("robot1"), "cause_t", lambda key: "graph")
        relay_out = f"bench/{session}/relay2"
        tap.tap(relay_out, "t", lambda key: "relay")
        tap.tap(bus.keys.pose("person"), "t", lambda key: "direct")
        graph.start_all(specs.robot_pair("robot1", "person", data_dir=tmp / "data", seed=seed))
        graph.start(specs.ServiceSpec("relay1", ["bench", "latency", "--relay", bus.keys.pose("person"),
                                                 f"bench/{session}/relay1", "target"]))
        graph.start(specs.ServiceSpec("relay2", ["bench", "latency", "--relay", f"bench/{session}/relay1", relay_out,
                                                 "cmd"]))
        mode = ModeOwner(bus, "play")
        graph.wait_for(lambda: tap.seen["graph"] > 0 and tap.seen["relay"] > 0, 60, "commands and relayed poses",
                       mode)
        hold(WARMUP_S, "the warm-up", graph, mode)
        load = measure_window(tap, graph, mode, seconds, progress)
        graph.check()
    poses = len(tap.samples["direct"])
    result = {"graph": {**stats(tap.samples["graph"]), "repeats": tap.repeats["graph"],
                        "first": stats(tap.first["graph"]),
                        "answered_pct": round(100.0 * tap.causes["graph"] / poses, 2) if poses else float("nan")},
              "relay": stats(tap.samples["relay"]), "direct": stats(tap.samples["direct"])}
    g, r = result["graph"]["p50_ms"], result["relay"]["p50_ms"]
    result["ratio_p50"] = round(g / r, 2) if r > 0 else float("inf")
    result.update({"seconds": seconds, "training_frames": frames, "rate_hz": RATE, "cpu": load["procs"],
                   "machine": load["machine"]})
    return result


def report(result: dict) -> str:
    g, r, d = result["graph"], result["relay"], result["direct"]
    lines = [f"pose → command latency, {RATE:.0f} Hz walker, {result['seconds']:g} s, matcher trained on "
             f"{result['training_frames']} frames; both paths through one router, at the same time",
             f"  {'path':<42}{'p50 ms':>9}{'p99 ms':>9}{'n':>7}",
             f"  {'bare relay: pose → relay1 → relay2 → bench':<42}{r['p50_ms']:>9.3f}{r['p99_ms']:>9.3f}{r['n']:>7}"
             "   (baseline)",
             f"  {'one hop: pose → bench':<42}{d['p50_ms']:>9.3f}{d['p99_ms']:>9.3f}{d['n']:>7}",
             f"  {'graph: pose → matcher → kinematics → bench':<42}{g['p50_ms']:>9.3f}{g['p99_ms']:>9.3f}{g['n']:>7}",
             f"  ratio p50 {result['ratio_p50']:.2f}",
             f"  graph: {g['repeats']} commands answered a pose already answered (a tick not woken by a pose); "
             f"first answers only p50 {g['first']['p50_ms']:.3f} ms, p99 {g['first']['p99_ms']:.3f} ms; "
             f"{g['answered_pct']:.1f}% of the {d['n']} poses answered",
             "  CPU % of one core: " + ", ".join(f"{n} {v['cpu_pct']:.1f}" for n, v in result["cpu"].items()),
             "  " + machine_line(result["machine"])]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench latency", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="measured seconds (default 20)")
    parser.add_argument("--minutes-training", type=float, default=2.0,
                        help="minutes of training data pre-written for the matcher (default 2)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--session", help="sbd session (default: bench-latency-<pid>)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--relay", nargs=3, metavar=("SRC", "DST", "QOS"), help=argparse.SUPPRESS)
    parser.add_argument("--mode", help=argparse.SUPPRESS)  # the relay is started like a service
    parser.add_argument("--connect", action="append", default=[], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.relay:
        return relay(*args.relay, args.connect)
    if not args.seconds > 0 or not args.minutes_training > 0:
        print("sbd bench latency: --seconds and --minutes-training must be > 0", file=sys.stderr)
        return 2
    progress = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else \
        (lambda line: print(line, flush=True))
    try:
        result = measure(args.seconds, args.minutes_training, args.seed, args.session, progress)
    except GraphError:
        return 1
    print(json.dumps(result) if args.json else report(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
