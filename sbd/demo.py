"""``sbd demo``: the whole graph in simulation, as separate processes over Zenoh — teach a style, play it
against a person the matcher has never seen, and report how well the style came across.

1. record: a simulated person walks (seed S) and a scripted teacher acts out the style with the broomstick
   robot; the demo presses *training* on the (virtual) button box, the matcher records.
2. play: *training* again; the person walks a new path (seed S + 1000) and the robot reacts through
   matcher → kinematics → simulated Create. With ``--compare`` the same path is played again with the
   ``master`` and ``random-patches`` algorithms, with the pursuit reference (follow at 1 m, the demo driving
   each robot in play, the kinematics stopped) and with the wizard of oz of seed 001 (mode ``imitate``: the scripted teacher acts the style
   on the play walk and puppets the robot live, its presses straight to ``action/<robot>``).
3. report: ``report.json`` (fidelity per algorithm, latency, ticks, actions) and ``report.png`` in ``--out``; with
   ``--style all`` one folder per style plus the confusion table.

Actions (``common.actions``): the teacher presses its style's happy/sad at situations of the person
(``STYLE_CUES``); the report's ``actions`` scores each generation's ``action/<robot>`` messages against where the
same situations recur on the play walk: precision and recall within ±1 s, beside a random-timing baseline (as many
actions at uniformly random times).

``--robots N`` teaches N robots side by side in one session, each its own style (``--styles``, default polite
and happy) with its own teacher and teaching box: each box's ui-buttons runs ``--robot R`` and so speaks on
``mode/R`` and ``ui/event/R`` only (docs/WIRE.md §10.1). They record at the same time, play at the same time
(and play the pursuit reference), and ``report.json`` is ``{"robots": {R: <the one-robot report>}}`` with each
generation scored against every robot's demonstration (``confusion``), plus a folder per robot.

Fidelity is ``common.fidelity``: the 1-D Wasserstein distance between the demonstration's and the
generation's style signature, per feature, over the demonstration's spread (lower is better).
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common import actions as acts
from common import fidelity
from common.bus import Bus, BusConfig
from common.timing import RateLoop, percentiles_ms
from sbd import graph, security
from sbd.graph import ROBOT, ServiceSpec
from sbd.procs import GraphError, Harness, free_port

STYLES = ("polite", "stalker", "happy", "burglar")
DANCE_STYLES = ("mirror", "counter", "sway")
ALGORITHMS = ("dancer", "master", "random-patches")
REFERENCES = ("pursuit", "imitate")  # follow at 1 m (planar only); the wizard of oz puppeting the robot (seed 001)
ACTION_TOL_S = 1.0  # a generated action within this of the situation's recurrence is a hit
RATE = 40.0
JOINTS = ("head_tilt", "body_roll", "body_pan", "body_tilt")


@dataclass(frozen=True)
class World:
    """What a demo kind runs: the leader, the teacher, what the matcher matches and which robot body."""

    channel: str          # pose | joints
    leader: str           # the entity the robot reacts to
    teacher: str          # the entity acting out the style while recording
    features: str         # the matcher's --features
    model: str            # the kinematics' --model
    device: tuple[str, ...]  # the device service's --driver and the driver's own options

    def leader_spec(self, seed: int) -> ServiceSpec:
        make = graph.walker if self.channel == "pose" else graph.puppet
        return make(self.leader, seed, name="leader")

    def teacher_spec(self, pair: "Pair", seed: int, puppet: bool = False) -> ServiceSpec:
        """The pair's scripted teacher; a scoped pair's presses go to its robot alone, and a ``puppet`` (imitate)
        drives its robot live."""
        robot = pair.robot if pair.scoped or puppet else None
        return graph.demonstrator(pair.style, seed, pair.teacher, self.leader, features=self.features,
                                  name=f"teacher{pair.suffix}", robot=robot)

    def device_args(self, pair: "Pair") -> tuple[str, ...]:
        """The device's --driver and options; a planar robot of several starts at its own place."""
        return (*self.device, *(("--y", str(pair.y)) if pair.y is not None else ()))

    def robot_spec(self, pair: "Pair") -> ServiceSpec:
        args = self.device_args(pair)
        return graph.device(args[0], pair.robot, *args[1:], name=f"robot{pair.suffix}")

    def state(self, msg: dict) -> tuple:
        return (msg["x"], msg["y"], msg["theta"]) if self.channel == "pose" else tuple(msg["position"])

    def signature(self, leader: np.ndarray, follower: np.ndarray) -> dict:
        if self.channel == "pose":
            return fidelity.signature(leader, follower, RATE)
        return fidelity.joints_signature(leader, follower, RATE, JOINTS)


PLANAR = World("pose", "person", "broom", "planar", "create", ("sim-create",))
DANCE = World("joints", "cat", "dog", "joints", "joints",
              ("sim-servos", "--joints", ",".join(JOINTS)))


@dataclass(frozen=True)
class Pair:
    """One robot, the teacher who shows it its style and its teaching box. The one-robot demo has one pair on the
    session-wide keys (robot1, the broom, box); ``--robots N`` has N, each box teaching its robot alone."""

    robot: str
    teacher: str
    box: str
    style: str
    suffix: str = ""          # after its processes' names ("": robot, matcher, teacher, ...)
    scoped: bool = False      # its ui-buttons runs --robot: mode/<robot>, ui/event/<robot> (docs/WIRE.md §10.1)
    y: float | None = None    # where a planar robot starts (sim-create --y)


PLACES = (-1.5, 1.5, 0.0, -2.5, 2.5)  # y of the 1st, 2nd, ... planar robot: apart, within the 6 m arena


def pairs_for(styles: list[str], world: World) -> list[Pair]:
    """The pairs of a demo: one on the session-wide keys for one style, else one robot per style."""
    planar = world is PLANAR
    if len(styles) == 1:
        return [Pair(ROBOT, world.teacher, "box", styles[0], y=-1.5 if planar else None)]
    return [Pair(f"robot{k}", f"{world.teacher}{k}", f"box{k}", style, str(k), True,
                 PLACES[(k - 1) % len(PLACES)] if planar else None) for k, style in enumerate(styles, 1)]


def secure_harness(tls_dir: str, session: str, world: World, pairs: list[Pair], out: Path) -> Harness:
    """``--tls DIR``: the graph over mutual TLS, its router enforcing the access control of every service the
    demo starts (as ``sbd up --tls``, docs/SECURITY.md §2); the demo itself is the lab operator (§3)."""
    from sbd.up import SecureHarness, secure_acl

    specs = [world.leader_spec(0), graph.dashboard("127.0.0.1:0")]
    for p in pairs:
        specs += [world.teacher_spec(p, 0), *graph.taught_robot(p.robot, p.teacher, p.box, leader=world.leader,
                                                               model=world.model, device_args=world.device_args(p))]
    out.mkdir(parents=True, exist_ok=True)
    return SecureHarness(tls_dir, str(secure_acl(tls_dir, specs, out / "acl.json")), session,
                         logs=out / "logs", out=None)


def port_or_free(port: int) -> int:
    """``port`` if nothing listens there (0: any), else a free one: a busy 8080 must not stop the demo."""
    import socket

    if port:
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
                return port
            except OSError:
                pass
    return free_port()


@dataclass
class Run:
    """What one phase sampled: leader and follower poses at 40 Hz, command latencies, matcher figures."""

    leader: list = field(default_factory=list)
    follower: list = field(default_factory=list)
    latencies: list = field(default_factory=list)
    times: list = field(default_factory=list)      # wall time of each sample
    actions: list = field(default_factory=list)    # (t, action): pressed (record) or sent to the robot (play)
    ticks: int = 0
    missed: int = 0

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.leader, dtype=float), np.asarray(self.follower, dtype=float)


class Progress:
    """A one-line progress bar on a terminal; a line every 10 s otherwise."""

    def __init__(self, label: str, total_s: float) -> None:
        self.label, self.total = label, total_s
        self.tty = sys.stderr.isatty()
        self.last = -1

    def show(self, done_s: float) -> None:
        if self.tty:
            width = 30
            filled = int(width * min(1.0, done_s / self.total))
            sys.stderr.write(f"\r  {self.label:<22} [{'#' * filled}{'.' * (width - filled)}] "
                             f"{done_s:5.1f}/{self.total:.0f} s")
            sys.stderr.flush()
        elif int(done_s // 10) != self.last:
            self.last = int(done_s // 10)
            print(f"  {self.label}: {done_s:.0f}/{self.total:.0f} s", flush=True)

    def end(self) -> None:
        if self.tty:
            sys.stderr.write("\n")


class Demo:
    """One demo run: start the graph, record, play, report. ``pairs``: the robots taught (default: one)."""

    def __init__(self, args: argparse.Namespace, out: Path, style: str, world: World,
                 pairs: list[Pair] | None = None) -> None:
        self.args, self.out, self.style, self.world = args, out, style, world
        self.pairs = pairs or pairs_for([style], world)
        tls = getattr(args, "tls", None)
        self.graph = Harness(args.session, logs=out / "logs", out=None) if tls is None else \
            secure_harness(tls, args.session, world, self.pairs, out)
        self.bus: Bus | None = None

    # -- the bus side of the demo ------------------------------------------------------------------------
    def connect(self) -> None:
        self.bus = Bus(BusConfig(session=self.args.session, mode="client", connect=[self.graph.router]))
        w = self.world
        entities = dict.fromkeys((w.leader, *(p.teacher for p in self.pairs), *(p.robot for p in self.pairs)))
        self.latest = {e: self.bus.latest(w.channel, e) for e in entities}
        self.mode_pub = self.bus.publisher("mode")  # the session-wide key: every robot (set_mode)
        # what each box's ui-buttons says: the session's mode, or its robot's (docs/WIRE.md §10.1)
        self.modes = {p.robot: self.bus.latest("mode", *((p.robot,) if p.scoped else ())) for p in self.pairs}
        self.buttons = {p.robot: self.bus.publisher("device/button", p.box) for p in self.pairs}
        self.cmd_pubs = {p.robot: self.bus.publisher("cmd", p.robot) for p in self.pairs}
        self._latencies: dict[str, list[float]] | None = None
        self._last_cause: dict[str, float] = {}
        for p in self.pairs:
            self.bus.subscribe("cmd", lambda key, msg, robot=p.robot: self._on_cmd(robot, msg), p.robot)
        # actions: pressed while recording (a scoped pair's on its own key), sent to each robot while playing
        self._actions: dict[str, list] | None = None
        self._presses: dict[str, list] | None = None
        self.bus.subscribe("ui/event", lambda key, msg: self._on_press(None, msg))
        for p in self.pairs:
            self.bus.subscribe("ui/event", lambda key, msg, robot=p.robot: self._on_press(robot, msg), p.robot)
            self.bus.subscribe("action", lambda key, msg, robot=p.robot: self._on_action(robot, msg), p.robot)
        first = self.pairs[0].robot
        self.mode, self.button_pub, self.cmd_pub = self.modes[first], self.buttons[first], self.cmd_pubs[first]

    def _on_cmd(self, robot: str, msg: dict) -> None:
        # the latency of a pose is that of the first command it caused (a later tick may answer it again)
        latencies = self._latencies
        if latencies is not None and "cause_t" in msg and msg["cause_t"] != self._last_cause.get(robot):
            self._last_cause[robot] = msg["cause_t"]
            latencies[robot].append(time.time() - msg["cause_t"])

    def _on_press(self, robot: str | None, msg: dict) -> None:
        presses = self._presses
        if presses is not None and msg["event"] == "action":
            for r in ([robot] if robot else list(presses)):
                if r in presses:
                    presses[r].append((msg["t"], msg["action"]))

    def _on_action(self, robot: str, msg: dict) -> None:
        actions = self._actions
        if actions is not None and robot in actions:
            actions[robot].append((msg["t"], msg["action"]))

    def matcher(self, op: str = "status", request: dict | None = None, robot: str | None = None) -> dict:
        robot = robot or self.pairs[0].robot
        return self.bus.call(self.bus.keys.srv("matcher", robot, op), request, timeout=5.0)

    def wait_mode(self, mode: str) -> None:
        for p in self.pairs:
            who = f"the matcher of {p.robot}" if len(self.pairs) > 1 else "the matcher"
            self.graph.wait_for(lambda: self.matcher(robot=p.robot)["mode"] == mode, 10, f"{who} to enter {mode}")

    def press(self, button: str, expect: str) -> None:
        """A tap on each teaching box at once, as the people teaching would do it, confirmed one step at a time
        (the box heard, ui-buttons changed the mode to ``expect``, the matcher followed): a press that was lost
        says where it was lost instead of failing later as a matcher that never played."""
        several = len(self.pairs) > 1
        uis = {p.robot: self.bus.keys.srv("ui-buttons", p.box, "status") for p in self.pairs}
        for p in self.pairs:
            self.graph.wait_for(lambda: self.buttons[p.robot].matched, 10,
                                f"ui-buttons to subscribe to {p.box}'s buttons" if several
                                else "ui-buttons to subscribe to the box's buttons")
        heard = {r: self.bus.call(ui, timeout=5.0)["buttons"] for r, ui in uis.items()}
        t0 = time.time()
        for p in self.pairs:
            for pressed in (True, False):
                self.buttons[p.robot].put({"t": t0, "button": button, "pressed": pressed})
        for p in self.pairs:
            ui, of = uis[p.robot], f" of {p.box}" if several else ""
            self.graph.wait_for(lambda: self.bus.call(ui, timeout=5.0)["buttons"] >= heard[p.robot] + 2, 5,
                                f"ui-buttons{of} to hear the {button} press (down and up)")
            latest = self.modes[p.robot]
            self.graph.wait_for(lambda: (m := latest.msg) is not None and m["t"] >= t0 and m["mode"] == expect, 5,
                                f"ui-buttons{of} to publish mode {expect} after the {button} press")
        self.wait_mode(expect)

    def set_mode(self, mode: str) -> None:
        self.mode_pub.put({"t": time.time(), "mode": mode})
        self.wait_mode(mode)

    def wait_devices(self, mode: str) -> None:
        """Until every robot's device says it is in ``mode``: a device started after the mode was said learns it
        from its owner's republish (within a second, docs/WIRE.md §7), and in ``idle`` it takes no motion
        command (docs/SECURITY.md §6)."""
        for p in self.pairs:
            status = self.bus.keys.srv("device", p.robot, "status")
            self.graph.wait_for(lambda: self.bus.call(status, timeout=5.0)["mode"] == mode, 10,
                                f"the device of {p.robot} to enter {mode}")

    def sample(self, label: str, seconds: float, followers: dict[str, str], pursuit=None) -> dict[str, Run]:
        """Sample the leader and each follower (``{robot: entity}``) at 40 Hz for ``seconds`` (once all are
        live): one Run per robot. With ``pursuit`` the demo drives each robot itself."""
        runs = {robot: Run() for robot in followers}
        self._latencies = {robot: run.latencies for robot, run in runs.items()}
        collected = {robot: run.actions for robot, run in runs.items()}
        if all(robot != entity for robot, entity in followers.items()):
            self._presses = collected   # recording: the teacher's presses
        else:
            self._actions = collected   # playing: what each robot is told to do
        loop = RateLoop(RATE)
        progress = Progress(label, seconds)
        start_status = {robot: self.matcher(robot=robot) for robot in followers}
        started = None
        while True:
            now = loop.wait()
            lead = self.latest[self.world.leader].fresh(0.25)
            fols = {robot: self.latest[entity].fresh(0.25) for robot, entity in followers.items()}
            if lead is None or any(f is None for f in fols.values()):
                if started is None:
                    self.graph.check()
                    continue
            else:
                if started is None:
                    started = time.monotonic()
                wall = time.time()
                for robot, run in runs.items():
                    run.times.append(wall)
                    run.leader.append(self.world.state(lead))
                    run.follower.append(self.world.state(fols[robot]))
                    if pursuit is not None:
                        v, omega = pursuit.command(run.follower[-1], run.leader[-1], 1 / RATE)
                        self.cmd_pubs[robot].put({"t": now, "kind": "drive", "v": v, "omega": omega,
                                                  "cause_t": lead["t"]})
            elapsed = time.monotonic() - started if started else 0.0
            progress.show(elapsed)
            if started is not None and elapsed >= seconds:
                break
        progress.end()
        self._latencies = self._presses = self._actions = None
        for robot, run in runs.items():
            end_status = self.matcher(robot=robot)
            run.ticks = end_status["counts"]["ticks"] - start_status[robot]["counts"]["ticks"]
            run.missed = end_status["loop"]["missed"] - start_status[robot]["loop"]["missed"]
        return runs

    def _label(self, what: str) -> str:
        styles = "+".join(p.style for p in self.pairs)
        return f"{styles}: {what}"

    # -- the phases ----------------------------------------------------------------------------------------
    def start_graph(self) -> None:
        a, g = self.args, self.graph
        data = self.out / "data"
        if data.exists():
            shutil.rmtree(data)  # the demo's own recordings of its previous run
        w = self.world
        several = len(self.pairs) > 1
        specs = [graph.router()]
        for p in self.pairs:
            specs += graph.taught_robot(p.robot, p.teacher, p.box, leader=w.leader, features=w.features,
                                        model=w.model, device_args=w.device_args(p),
                                        data_dir=data / p.robot if several else data, seed=a.seed,
                                        scoped=p.scoped, suffix=p.suffix)
        g.start_all(specs)
        if not a.headless:
            http = f"127.0.0.1:{port_or_free(a.http_port)}"
            g.start(graph.dashboard(http))
            print(f"  dashboard at http://{http}/", flush=True)
        self.connect()
        g.wait_alive(self.bus, specs)

    def record(self) -> dict[str, Run]:
        a, g = self.args, self.graph
        w = self.world
        specs = [w.leader_spec(a.seed), *(w.teacher_spec(p, a.seed + k) for k, p in enumerate(self.pairs))]
        g.start_all(specs)
        g.wait_alive(self.bus, specs)
        self.press("training", "record")
        runs = self.sample(self._label("record"), a.record_s, {p.robot: p.teacher for p in self.pairs})
        g.stop("leader", *(f"teacher{p.suffix}" for p in self.pairs))
        return runs

    def play(self, algorithm: str, first: bool) -> dict[str, Run]:
        """Play the unseen path with ``algorithm`` (or a reference: pursuit, imitate) from the same start."""
        a, g = self.args, self.graph
        if first:
            self.press("training", "play")  # the recording is committed
        else:
            self.set_mode("idle")
        w = self.world
        g.stop(*(f"robot{p.suffix}" for p in self.pairs), "leader", *(f"teacher{p.suffix}" for p in self.pairs))
        kinematics = [graph.kinematics(p.robot, w.model, w.leader, name=f"kinematics{p.suffix}") for p in self.pairs]
        if algorithm == "imitate":
            return self.imitate(kinematics)
        pursuit = None
        if algorithm == "pursuit":
            from services.kinematics.profiles import load_diff_drive_profile
            from services.kinematics.pursuit import Pursuit
            pursuit = Pursuit(load_diff_drive_profile("create"))
            # the reference alone drives each robot, in play (a device takes no drive in idle: docs/SECURITY.md
            # §6): the kinematics, which would follow the matcher's targets, is stopped meanwhile
            g.stop(*(k.name for k in kinematics))
        else:
            for p in self.pairs:
                self.matcher("swap", {"algorithm": algorithm}, robot=p.robot)
        specs = [*(w.robot_spec(p) for p in self.pairs), w.leader_spec(a.seed + 1000),
                 *(k for k in kinematics if pursuit is None and k.name not in g.children)]  # back after pursuit
        g.start_all(specs)
        g.wait_alive(self.bus, specs)
        if not first:
            self.set_mode("play")
        self.wait_devices("play")
        return self.sample(self._label(f"play {algorithm}"), a.play_s, {p.robot: p.robot for p in self.pairs},
                           pursuit)

    def imitate(self, kinematics: list[ServiceSpec]) -> dict[str, Run]:
        """Seed 001's wizard of oz on the unseen path: each teacher acts its style there and puppets its robot
        live (mode ``imitate``: the matcher is idle, the kinematics follows the teacher's targets)."""
        a, g, w = self.args, self.graph, self.world
        specs = [*(w.robot_spec(p) for p in self.pairs), w.leader_spec(a.seed + 1000),
                 *(w.teacher_spec(p, a.seed + k, puppet=True) for k, p in enumerate(self.pairs)),
                 *(k for k in kinematics if k.name not in g.children)]  # back after pursuit
        g.start_all(specs)
        g.wait_alive(self.bus, specs)
        self.set_mode("imitate")
        self.wait_devices("imitate")
        return self.sample(self._label("imitate"), a.play_s, {p.robot: p.robot for p in self.pairs})

    def algorithms(self) -> list[str]:
        """What is played: the dancer; with --compare the other algorithms and pursuit; several robots always
        play pursuit too (each must beat it)."""
        planar = self.world is PLANAR
        if self.args.compare:
            return [*ALGORITHMS, "pursuit", "imitate"] if planar else [*ALGORITHMS, "imitate"]
        return ["dancer", "pursuit"] if len(self.pairs) > 1 and planar else ["dancer"]

    def run(self) -> dict:
        """The report: the one-robot report, or with several pairs ``{"robots": {robot: report}}``."""
        try:
            self.start_graph()
            demos = self.record()
            plays: dict[str, dict[str, Run]] = {p.robot: {} for p in self.pairs}
            for k, algorithm in enumerate(self.algorithms()):
                for robot, run in self.play(algorithm, first=(k == 0)).items():
                    plays[robot][algorithm] = run
            datasets = {p.robot: self.matcher("datasets", robot=p.robot)["datasets"] for p in self.pairs}
        finally:
            if self.bus is not None:
                self.bus.close()
            self.graph.close()
        if len(self.pairs) == 1:
            robot = self.pairs[0].robot
            return report(self.style, self.args, self.world, demos[robot], plays[robot], datasets[robot], self.out)
        return team_report(self.pairs, self.args, self.world, demos, plays, datasets, self.out)


def report(style: str, args: argparse.Namespace, world: World, demo: Run, plays: dict[str, Run], datasets: list,
           out: Path) -> dict:
    demo_sig = world.signature(*demo.arrays())
    fid, sigs = {}, {}
    for name in (*ALGORITHMS, *REFERENCES):
        if name in plays and len(plays[name].leader) > 2:
            sigs[name] = world.signature(*plays[name].arrays())
            fid[name] = round(fidelity.fidelity(demo_sig, sigs[name], mirror=world is PLANAR), 4)
        else:
            fid[name] = None
    dancer = plays["dancer"]
    lat = percentiles_ms(dancer.latencies)
    result = {
        "style": style, "record_s": args.record_s, "play_s": args.play_s, "ticks": dancer.ticks,
        "missed_ticks": dancer.missed, "latency_ms": {"p50": lat["p50_ms"], "p99": lat["p99_ms"]},
        "fidelity": fid, "confusion": {}, "actions": action_report(style, world, demo, plays),
        "demonstration": world_summary(world, demo_sig),
        "generation": {k: world_summary(world, v) for k, v in sigs.items()},
        "datasets": datasets, "seed": args.seed,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(result, indent=2, default=float))
    plot(out / "report.png", style, world, demo, plays, demo_sig, sigs)
    np.savez_compressed(out / "runs.npz", demo_leader=demo.arrays()[0], demo_follower=demo.arrays()[1],
                        **{f"{k}_leader": v.arrays()[0] for k, v in plays.items()},
                        **{f"{k}_follower": v.arrays()[1] for k, v in plays.items()})
    result["_signatures"] = {"demo": demo_sig, "dancer": sigs.get("dancer")}
    return result


def action_report(style: str, world: World, demo: Run, plays: dict[str, Run]) -> dict | None:
    """How well each generation places the style's actions (``common.actions``): where the demonstration's
    situations recur on the play walk (the style's cues run on that person) against the robot's ``action/``
    messages, precision and recall within ``ACTION_TOL_S``; ``random``: the dancer's actions at random times."""
    from services.tracker.sim_demonstrator import STYLE_CUES

    cues = STYLE_CUES.get(style) if world is PLANAR else None
    if not cues:
        return None
    out: dict = {"cues": [f"{c.action} when the person {c.when}" for c in cues], "tolerance_s": ACTION_TOL_S,
                 "demonstrated": len(demo.actions), "scores": {}}
    for name, run in plays.items():
        if name == "pursuit" or len(run.times) < 2:
            continue
        lead = np.asarray(run.leader, float)
        expected = acts.cue_events(run.times, lead[:, :2], cues)
        span = (run.times[0], run.times[-1])
        generated = [(t, a) for t, a in run.actions if span[0] <= t <= span[1]]
        out["scores"][name] = acts.score(generated, expected, ACTION_TOL_S)
        if name == "dancer":
            out["random"] = acts.random_baseline(generated, expected, span, ACTION_TOL_S, seed=1)
    return out


def team_report(pairs: list[Pair], args: argparse.Namespace, world: World, demos: dict[str, Run],
                plays: dict[str, dict[str, Run]], datasets: dict[str, list], out: Path) -> dict:
    """Several robots taught side by side: each robot's one-robot report (in ``out/<robot>/`` with its plot),
    its ``confusion`` row — its generation scored against every robot's demonstration — and whether it is
    closest to its own and beats the pursuit reference; ``out/report.json`` is ``{"robots": {robot: ...}}``."""
    results = {p.robot: report(p.style, args, world, demos[p.robot], plays[p.robot], datasets[p.robot],
                               out / p.robot) for p in pairs}
    table = fidelity.confusion({r: res["_signatures"]["dancer"] for r, res in results.items()},
                               {r: res["_signatures"]["demo"] for r, res in results.items()},
                               mirror=world is PLANAR)
    robots = {}
    for p in pairs:
        r = {k: v for k, v in results[p.robot].items() if k != "_signatures"}
        row, fid = table[p.robot], r["fidelity"]
        r.update({"robot": p.robot, "confusion": {k: round(v, 4) for k, v in row.items()},
                  "closest_to_own": min(row, key=row.get) == p.robot,
                  "beats_pursuit": fid.get("pursuit") is not None and fid["dancer"] < fid["pursuit"]})
        (out / p.robot / "report.json").write_text(json.dumps(r, indent=2, default=float))
        robots[p.robot] = r
    result = {"robots": robots}
    (out / "report.json").write_text(json.dumps(result, indent=2, default=float))
    return result


def team_summary(result: dict) -> str:
    robots = result["robots"]
    lines = []
    for robot, r in robots.items():
        lines.append(f"{robot}: " + summary(r))
    lines.append(confusion_table({robot: r["confusion"] for robot, r in robots.items()}))
    lines.append("  beats pursuit: " + ", ".join(
        f"{robot} {'yes' if r['beats_pursuit'] else 'NO'} ({r['fidelity']['dancer']:.3f} vs "
        f"{r['fidelity']['pursuit']:.3f})" for robot, r in robots.items()))
    return "\n".join(lines)


def world_summary(world: World, sig: dict) -> dict:
    if world is PLANAR:
        return fidelity.summary(sig)
    return {k: round(float(np.mean(np.abs(v))), 4) for k, v in sig.items()}


def plot(path: Path, style: str, world: World, demo: Run, plays: dict[str, Run], demo_sig: dict,
         sigs: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if world is not PLANAR:
        return plot_dance(plt, path, style, demo, plays, demo_sig, sigs)
    names = list(fidelity.FEATURES)
    fig = plt.figure(figsize=(15, 8))
    grid = fig.add_gridspec(2, len(names))
    ax = fig.add_subplot(grid[0, :2])
    lead, fol = demo.arrays()
    ax.plot(lead[:, 0], lead[:, 1], color="0.6", lw=1, label="person")
    ax.plot(fol[:, 0], fol[:, 1], color="k", lw=1.2, label="teacher (broom)")
    ax.set_title(f"{style}: demonstration")
    ax2 = fig.add_subplot(grid[0, 2:4])
    for name, run in plays.items():
        lead, fol = run.arrays()
        if name == "dancer":
            ax2.plot(lead[:, 0], lead[:, 1], color="0.6", lw=1, label="person (unseen path)")
        ax2.plot(fol[:, 0], fol[:, 1], lw=1.2, label=f"robot: {name}")
    ax2.set_title(f"{style}: generation")
    for a in (ax, ax2):
        a.set_xlim(-3, 3)
        a.set_ylim(-3, 3)
        a.set_aspect("equal")
        a.legend(fontsize=7, loc="upper right")
    for k, feat in enumerate(names):
        a = fig.add_subplot(grid[1, k])
        a.hist(demo_sig[feat], bins=30, density=True, alpha=0.5, color="k", label="demonstrated")
        if "dancer" in sigs:
            a.hist(sigs["dancer"][feat], bins=30, density=True, alpha=0.5, color="tab:blue", label="generated")
        a.set_title(feat, fontsize=9)
        if k == 0:
            a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_dance(plt, path: Path, style: str, demo: Run, plays: dict[str, Run], demo_sig: dict, sigs: dict) -> None:
    """Joint traces (demonstration and generation) and the distributions of follower − leader per joint."""
    fig, axes = plt.subplots(3, len(JOINTS), figsize=(15, 9))
    for j, name in enumerate(JOINTS):
        for row, (label, run) in enumerate((("demonstration", demo), ("generation (dancer)", plays["dancer"]))):
            lead, fol = run.arrays()
            n = min(len(lead), int(10 * RATE))
            t = np.arange(n) / RATE
            axes[row, j].plot(t, lead[:n, j], color="0.6", lw=1, label="leader (puppet)")
            axes[row, j].plot(t, fol[:n, j], color="k" if row == 0 else "tab:blue", lw=1.2, label="follower")
            axes[row, j].set_title(f"{name}: {label}", fontsize=9)
        axes[2, j].hist(demo_sig[f"{name}_rel"], bins=30, density=True, alpha=0.5, color="k", label="demonstrated")
        if "dancer" in sigs:
            axes[2, j].hist(sigs["dancer"][f"{name}_rel"], bins=30, density=True, alpha=0.5, color="tab:blue",
                            label="generated")
        axes[2, j].set_title(f"{name}: follower − leader", fontsize=9)
    axes[0, 0].legend(fontsize=7)
    axes[2, 0].legend(fontsize=7)
    fig.suptitle(f"dance, style {style}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary(result: dict) -> str:
    f = result["fidelity"]
    lines = [f"style {result['style']}: recorded {result['record_s']:.0f} s, played {result['play_s']:.0f} s, "
             f"{result['ticks']} ticks, {result['missed_ticks']} missed, "
             f"latency p50 {result['latency_ms']['p50']:.2f} ms p99 {result['latency_ms']['p99']:.2f} ms",
             "  fidelity (lower is better): " + ", ".join(f"{k} {v:.3f}" for k, v in f.items() if v is not None)]
    if result.get("actions"):
        lines.append(actions_line(result["actions"]))
    d, g = result["demonstration"], result["generation"].get("dancer", {})
    if "mean_distance" not in d:
        return "\n".join(lines)
    lines.append(f"  {'':14}{'distance m':>11}{'speed m/s':>11}{'still':>8}{'turn rad/s':>12}")
    for label, s in (("demonstrated", d), ("dancer", g)):
        if s:
            lines.append(f"  {label:14}{s['mean_distance']:>11.2f}{s['mean_speed']:>11.2f}"
                         f"{s['still_share']:>8.2f}{s['mean_turn_rate']:>12.2f}")
    return "\n".join(lines)


def actions_line(a: dict) -> str:
    """The actions of a report in one line: precision/recall (hits of generated/expected) per generation."""
    def pr(s: dict) -> str:
        f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        return f"P {f(s['precision'])} R {f(s['recall'])}"

    parts = [f"{name} {pr(s)} ({s['hits']} of {s['generated']}/{s['expected']})" for name, s in a["scores"].items()]
    if "random" in a:
        parts.insert(1, f"random timing {pr(a['random'])}")
    return (f"  actions ({'; '.join(a['cues'])}; {a['demonstrated']} pressed, ±{a['tolerance_s']:g} s): "
            + ", ".join(parts))


def confusion_table(table: dict) -> str:
    styles = list(table)
    lines = ["confusion (generation of row, scored against the demonstration of column; lower is better)",
             f"  {'':10}" + "".join(f"{s:>10}" for s in styles)]
    for g in styles:
        row = table[g]
        best = min(row, key=row.get)
        lines.append(f"  {g:10}" + "".join(f"{row[d]:>9.3f}{'*' if d == best else ' '}" for d in styles))
    own = sum(min(table[g], key=table[g].get) == g for g in styles)
    lines.append(f"  closest to its own demonstration: {own} of {len(styles)}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--style", choices=[*STYLES, *DANCE_STYLES, "all"],
                        help=f"planar: {', '.join(STYLES)} (default happy); with --dance: "
                             f"{', '.join(DANCE_STYLES)} (default mirror); or all")
    parser.add_argument("--dance", action="store_true", help="the dancing puppet and servo spines (seed 001)")
    parser.add_argument("--record-s", type=float, default=60.0, help="seconds of demonstration (default 60)")
    parser.add_argument("--play-s", type=float, default=60.0, help="seconds of play per algorithm (default 60)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--compare", action="store_true", help="also play master, random-patches, pursuit and "
                        "imitate (the wizard of oz of seed 001: the teacher puppets the robot live)")
    parser.add_argument("--headless", action="store_true", help="no dashboard")
    parser.add_argument("--http-port", type=int, default=8080, help="dashboard port (0: a free one)")
    parser.add_argument("--robots", type=int, default=1,
                        help="teach this many robots side by side, each its own style (planar only; default 1)")
    parser.add_argument("--styles", help="with --robots N: the N styles, comma-separated (default polite,happy,...)")
    parser.add_argument("--session", default="demo")
    parser.add_argument("--out", default="out/demo")
    security.add_operator_tls(parser)
    args = parser.parse_args(argv)
    if args.tls is not None and (args.robots != 1 or args.styles or (args.compare and not args.dance)):
        print("sbd demo: --tls: the pursuit reference (--compare, --robots) drives the robots itself (cmd), "
              "which the operator's identity may not (docs/SECURITY.md §3)", file=sys.stderr)
        return 2
    world = DANCE if args.dance else PLANAR
    known = DANCE_STYLES if args.dance else STYLES
    args.style = args.style or known[0 if args.dance else 2]
    if args.style not in (*known, "all"):
        print(f"sbd demo: style {args.style!r} is not a {'dance' if args.dance else 'planar'} style: "
              f"{', '.join(known)}", file=sys.stderr)
        return 2
    if args.record_s <= 2 or args.play_s <= 2:
        print("sbd demo: --record-s and --play-s must be over 2 s", file=sys.stderr)
        return 2
    out = Path(args.out)
    if args.robots != 1 or args.styles:
        return main_team(args, out)
    styles = list(known) if args.style == "all" else [args.style]
    results = {}
    started = time.monotonic()
    for style in styles:
        folder = out / style if args.style == "all" else out
        print(f"sbd demo: {style} (logs in {folder / 'logs'})", flush=True)
        try:
            results[style] = Demo(args, folder, style, world).run()
        except GraphError as exc:
            print(f"sbd demo: {exc}", file=sys.stderr)
            return 1
        print(summary(results[style]), flush=True)
    if len(styles) > 1:
        demos = {s: r["_signatures"]["demo"] for s, r in results.items()}
        gens = {s: r["_signatures"]["dancer"] for s, r in results.items()}
        table = fidelity.confusion(gens, demos)
        for style, r in results.items():
            r["confusion"] = table[style]
            (out / style / "report.json").write_text(json.dumps({k: v for k, v in r.items() if k != "_signatures"},
                                                                indent=2, default=float))
        (out / "confusion.json").write_text(json.dumps(table, indent=2))
        print(confusion_table(table))
    print(f"sbd demo: done in {time.monotonic() - started:.0f} s; reports in {out}/")
    return 0


def main_team(args: argparse.Namespace, out: Path) -> int:
    """``sbd demo --robots N [--styles A,B,...]``: N robots taught side by side in one session."""
    def refuse(why: str) -> int:
        print(f"sbd demo: {why}", file=sys.stderr)
        return 2

    if args.dance:
        return refuse("--robots: several robots are taught planar styles only (not with --dance)")
    if args.style == "all":
        return refuse("--robots: name the robots' styles with --styles, not --style all")
    if args.robots < 2:
        return refuse(f"--robots must be 2 or more with --styles, got {args.robots}")
    default = ["polite", "happy", *(s for s in STYLES if s not in ("polite", "happy"))]
    styles = args.styles.split(",") if args.styles else [default[k % len(default)] for k in range(args.robots)]
    unknown = [s for s in styles if s not in STYLES]
    if unknown:
        return refuse(f"--styles: unknown style {unknown[0]!r}; known: {', '.join(STYLES)}")
    if len(styles) != args.robots:
        return refuse(f"--styles names {len(styles)} styles for --robots {args.robots}")
    pairs = pairs_for(styles, PLANAR)
    started = time.monotonic()
    print(f"sbd demo: {', '.join(f'{p.robot} {p.style}' for p in pairs)} side by side (logs in {out / 'logs'})",
          flush=True)
    try:
        result = Demo(args, out, "+".join(styles), PLANAR, pairs).run()
    except GraphError as exc:
        print(f"sbd demo: {exc}", file=sys.stderr)
        return 1
    print(team_summary(result), flush=True)
    print(f"sbd demo: done in {time.monotonic() - started:.0f} s; reports in {out}/")
    return 0
