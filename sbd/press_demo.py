"""``sbd demo --press [--headless] [--out out/press]``: PRESS (seed 003) in simulation with a scripted user.

The graph's services run in this process, each on its own Zenoh client session of a router session of its own
(the real services, as ``sbd run`` makes them from ``sbd/graph.py``'s specs): the simulated SO-101 ``arm1``
and its kinematics, a simulated twin ``arm1-sim`` and its kinematics (plays go there first, docs/MOTIONS.md §4),
the motions service, ui-buttons (``--home imitate``) and the hand tracker on a synthetic webcam video
(``--video``, the glove of services/tracker/hand_synthetic.py, ``--robot arm1``). The scripted user shows the
arm ``sbd bench press``'s circle with a closed hand and says the commands; each phrase is a Festival WAV (white
noise at 20 dB mixed in) decided by the real recogniser (services/ui_buttons/speech.py) and published as
``ui/command`` (source ``speech``), as ui-buttons ``--speech`` does for a microphone:

imitate (the hand closed: the arm follows, the green path) → "hey record" (countdown, then the circle traced:
the red path the motions service records) → "stop" → "hey edit" → "hey bigger" → "hey undo" → "stop" →
"hey play" (on the twin, to the end) → "stop".

Each step is confirmed on the bus before the next: the mode ui-buttons publishes, ``program/arm1`` (mode,
program, version, recording, playing) and the stored versions (``srv/motions/arm1/get``): the recording is one
version, bigger makes a second ×1.1 about the centroid, undo selects the first again bit for bit, the play
completes on the twin. ``--out`` gets ``report.json``, ``report.txt`` and ``press.png`` (the imitated path
green, the recorded one red, the played one blue, the circle grey). Exit 1 when a step is not confirmed.
``--commands typed`` types the words instead (no Festival needed).
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from common.bus import Bus, BusConfig, open_session
from common.service import Service, bus_config
from common.timing import wait_for
from common.workspace import WorkspaceMap
from sbd import graph, registry
from sbd.bench.ik import shapes
from sbd.bench.press import FOV_DEG, SIZE, SNR_DB, offsets, reference, rmse
from sbd.compose import localise
from sbd.procs import free_port

ROBOT, TWIN, BOX, HAND = "arm1", "arm1-sim", "box", "hand"
FPS = 30.0
STEP_TIMEOUT_S = 20.0    # generous: a loaded machine decodes and steps slowly


@dataclass(frozen=True)
class Script:
    """The scripted user's timeline, in seconds of the video (our choice)."""

    shape: str = "circle"
    speed_m_s: float = 0.05      # along the shape (sbd bench ik's)
    close_at: float = 1.0        # the hand closes (imitate follows it) and moves to the shape's start
    at_start: float = 3.0
    say_record: float = 3.0
    trace_at: float = 8.0        # leaves time to decide "hey record" and to count down
    countdown_s: float = 1.0
    hold_s: float = 1.0          # after the lap, still at the start, before saying "stop"
    open_after_s: float = 3.0    # the hand opens this long after "stop" is said (no more targets)

    @property
    def lap_s(self) -> float:
        return shapes()[self.shape][1] / self.speed_m_s

    @property
    def say_stop(self) -> float:
        return self.trace_at + self.lap_s + self.hold_s

    @property
    def end(self) -> float:
        return self.say_stop + self.open_after_s + 1.0


#: ``--quick``: a faster user and a shorter countdown; typed words leave no time to decide, so less slack
QUICK = {"spoken": Script(speed_m_s=0.15, close_at=0.5, at_start=1.5, say_record=1.5, trace_at=4.5,
                          countdown_s=0.5, hold_s=0.5, open_after_s=2.0),
         "typed": Script(speed_m_s=0.15, close_at=0.3, at_start=1.0, say_record=1.0, trace_at=2.0,
                         countdown_s=0.5, hold_s=0.3, open_after_s=0.7)}
QUICK_SIZE = (320, 240)   # --quick: a smaller webcam (the glove's palm still ~37 px across at 0.6 m)


def hand_script(script: Script, ws: WorkspaceMap) -> tuple[np.ndarray, np.ndarray, list[bool], np.ndarray]:
    """Frame times, camera-frame hand positions, closed flags, and the shape (robot frame, dense)."""
    centre = (ws.robot_low + ws.robot_high) / 2
    shape, perimeter = shapes()[script.shape]
    dense = reference(shape, centre, 0.0005, perimeter)
    start, rest = dense[0], centre + np.array([0.0, -0.05, -0.08])
    t = np.arange(int(script.end * FPS)) / FPS
    robot = []
    for now in t:
        if now < script.at_start:   # rest, then to the start: a smooth step
            s = np.clip((now - script.close_at) / (script.at_start - script.close_at), 0.0, 1.0)
            s = s * s * (3 - 2 * s)
            robot.append(rest + s * (start - rest))
        elif script.trace_at <= now < script.trace_at + script.lap_s:
            robot.append(centre + np.array([0.0, *shape((now - script.trace_at) / script.lap_s)]))
        else:
            robot.append(start)
    closed = [bool(script.close_at <= now < script.say_stop + script.open_after_s) for now in t]
    return t, np.array([ws.to_camera(p) for p in robot]), closed, dense


class InProcessGraph:
    """The graph's services in this process: a router session, and each service ``serve``-d on a client bus of
    its own in a thread (what ``sbd run`` would start as a process)."""

    def __init__(self, session: str) -> None:
        self.session = session
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.router = open_session(BusConfig(mode="router", listen=[self.endpoint]))
        self.running: list[tuple[Service, Bus, threading.Event, threading.Thread]] = []
        self.errors: list[str] = []

    def start(self, spec: graph.ServiceSpec) -> Service:
        argv = localise(spec.argv, self.endpoint, self.session)
        cls, options = registry.options_for(argv[1], argv[2:])
        service = cls(options)
        bus, stop = Bus(bus_config(options)), threading.Event()

        def serve() -> None:
            try:
                service.serve(bus, stop)
            except BaseException as exc:  # reported by the demo: a thread's exception is otherwise lost
                self.errors.append(f"{spec.name}: {exc!r}")

        thread = threading.Thread(target=serve, name=f"serve-{spec.name}", daemon=True)
        thread.start()
        self.running.append((service, bus, stop, thread))
        return service

    def check(self) -> None:
        if self.errors:
            raise RuntimeError("a service failed: " + "; ".join(self.errors))

    def close(self) -> None:
        for _, _, stop, _ in self.running:
            stop.set()
        for service, bus, _, thread in reversed(self.running):
            thread.join(5.0)
            bus.close()
        self.router.close()


class Speaker:
    """The scripted user's voice: each phrase a Festival WAV with noise, decided by the real recogniser (or, with
    ``typed``, the words parsed as ``sbd command`` parses them)."""

    def __init__(self, mode: str, voice: str, cache: Path, seed: int) -> None:
        self.mode, self.voice, self.cache = mode, voice, cache
        self.rng = np.random.default_rng(seed)
        self.recogniser = None
        if mode == "spoken":
            from services.ui_buttons.speech import Recogniser, festival_available

            if not festival_available((voice,)):
                raise RuntimeError("spoken commands need festival and its voices (apt: festival "
                                   "festvox-us-slt-hts festvox-kallpc16k); or --commands typed")
            self.recogniser = Recogniser()

    def say(self, text: str) -> tuple[dict | None, dict]:
        """The ``ui/command`` heard (None when nothing was) and what happened (heard, confidence, seconds)."""
        from services.ui_buttons.words import parse

        t0 = time.monotonic()
        if self.recogniser is None:
            return parse(text, wake=False).message(time.time(), "typed"), {"said": text, "heard": text}
        from services.ui_buttons.speech import mix_noise, read_wav, synthesise

        (path,) = synthesise([(text, self.voice, 1.0)], self.cache)
        audio = mix_noise(read_wav(path), SNR_DB, self.rng)
        def microphone():   # the audio arrives as it is said, in 0.1 s blocks
            for i in range(0, len(audio), 1600):
                time.sleep(max(0.0, t0 + (i + 1600) / 16000 - time.monotonic()))
                yield audio[i:i + 1600]

        heard = list(self.recogniser.stream(microphone()))
        said = {"said": text, "heard": [h.text if h.command else f"({h.reason})" for h in heard],
                "audio_s": round(len(audio) / 16000, 3), "decided_s": round(time.monotonic() - t0, 3)}
        commands = [h for h in heard if h.command is not None]
        if not commands:
            return None, said
        said["confidence"] = round(commands[0].confidence, 3)
        return commands[0].command.message(time.time(), "speech", confidence=commands[0].confidence), said


class Watch:
    """The demo's bus: the mode, ``program/arm1``, the arm's and the twin's effector (with the mode then)."""

    def __init__(self, endpoint: str, session: str) -> None:
        self.bus = Bus(BusConfig(session=session, mode="client", connect=[endpoint]))
        self.mode = self.bus.latest("mode")
        self.program = self.bus.latest("program", ROBOT)
        self.paths: dict[str, list[tuple[float, str, list[float]]]] = {ROBOT: [], TWIN: []}
        self.hand_t0: float | None = None
        for robot in (ROBOT, TWIN):
            self.bus.subscribe("state", lambda key, msg, r=robot: self._on_state(r, msg), robot)
        self.bus.subscribe("hand", self._on_hand, HAND)
        self.words = self.bus.publisher("ui/command")

    def _on_state(self, robot: str, msg: dict) -> None:
        mode = self.mode.msg["mode"] if self.mode.msg else "?"
        if "effector" in msg:
            self.paths[robot].append((msg["t"], mode, list(msg["effector"])))

    def _on_hand(self, key: str, msg: dict) -> None:
        if self.hand_t0 is None:
            self.hand_t0 = msg["t"]   # the video's first frame: the script's clock starts here

    def motions(self, op: str, request: dict | None = None) -> dict:
        return self.bus.call(self.bus.keys.srv("motions", ROBOT, op), request, timeout=5.0)


class Flow:
    """The steps, each confirmed before the next; ``report`` collects what each one saw."""

    def __init__(self, graph_: InProcessGraph, watch: Watch, speaker: Speaker, script: Script) -> None:
        self.graph, self.watch, self.speaker, self.script = graph_, watch, speaker, script
        self.steps: list[dict] = []

    def wait(self, predicate: Callable[[], Any], what: str, timeout: float = STEP_TIMEOUT_S) -> Any:
        def checked() -> Any:
            self.graph.check()
            return predicate()
        return wait_for(checked, timeout, what, interval=0.02)

    def at(self, video_s: float) -> None:
        """Until ``video_s`` seconds of the hand video have played."""
        t0 = self.wait(lambda: self.watch.hand_t0, "the hand tracker's first frame")
        delay = t0 + video_s - time.time()
        if delay > 0:
            time.sleep(delay)

    def program(self) -> dict:
        return self.watch.program.msg or {}

    def mode(self) -> str | None:
        return self.watch.mode.msg["mode"] if self.watch.mode.msg else None

    def step(self, text: str, expect_mode: str | None, confirm: Callable[[], Any], what: str) -> dict:
        """Say ``text``, publish what was heard, wait for ``expect_mode`` (if any) and ``confirm()``."""
        t_said = time.time()
        msg, said = self.speaker.say(text)
        if msg is None:
            raise RuntimeError(f"{text!r} was not heard as a command: {said['heard']}")
        self.watch.words.put(msg)
        if expect_mode is not None:
            self.wait(lambda: self.mode() == expect_mode, f"mode {expect_mode} after {text!r}")
        seen = self.wait(confirm, what)
        entry = {"step": text, "command": msg["command"], **said, "mode": self.mode(),
                 "confirmed_after_s": round(time.time() - t_said, 3), "confirmed": what,
                 **(seen if isinstance(seen, dict) else {})}
        self.steps.append(entry)
        print(f"  {text!r:16s} heard {entry['heard']} -> mode {entry['mode']}; {what} "
              f"({entry['confirmed_after_s']:.2f} s)", flush=True)
        return entry


def centroid_scale(a: np.ndarray, b: np.ndarray) -> float:
    """How much larger ``b`` is than ``a`` about their centroids (RMS distance ratio)."""
    da = np.linalg.norm(a - a.mean(axis=0), axis=1)
    db = np.linalg.norm(b - b.mean(axis=0), axis=1)
    return float(np.sqrt(np.mean(db ** 2) / np.mean(da ** 2)))


def run_flow(flow: Flow, dense: np.ndarray) -> dict:
    s, w = flow.script, flow.watch
    flow.at(s.say_record)
    rec = flow.step("hey record", "record", lambda: (p := flow.program()).get("recording") and
                    {"recording": p["recording"], "starts_in_s": round(p.get("starts_in", 0.0), 3),
                     "starts_at_video_s": round(time.time() + p.get("starts_in", 0.0) - w.hand_t0, 3)},
                    "program/arm1 records")
    if rec["starts_at_video_s"] > s.trace_at:
        raise RuntimeError(f"the recording starts at {rec['starts_at_video_s']:.2f} s of the video, after the "
                           f"trace began ({s.trace_at:g} s): the machine decided 'hey record' too slowly")
    name = rec["recording"]
    flow.at(s.say_stop)

    def stored(versions: int, current: Callable[[int], bool]) -> dict | None:
        """The program's stored versions once there are ``versions`` and the current one passes ``current``."""
        p = flow.program()
        if p.get("program") != name or p.get("recording") or not current(int(p.get("version", -1))):
            return None
        got = w.motions("get", {"name": name})
        ok = len(got["versions"]) == versions and current(got["current"]) and got["current"] == p["version"]
        return {"versions": got["versions"], "current": got["current"]} if ok else None

    first = flow.step("stop", "imitate", lambda: stored(1, lambda v: True), "one stored version, selected")
    v_rec = first["current"]
    v0 = w.motions("get", {"name": name, "version": v_rec})["program"]
    flow.step("hey edit", "edit", lambda: flow.program().get("mode") == "edit", "program/arm1 in edit")
    big = flow.step("hey bigger", None, lambda: stored(2, lambda v: v != v_rec), "a second version, selected")
    v1 = w.motions("get", {"name": name, "version": big["current"]})["program"]
    flow.step("hey undo", None, lambda: stored(2, lambda v: v == v_rec), "the first version selected again")
    undone = w.motions("get", {"name": name})["program"]
    flow.step("stop", "imitate", lambda: True, "back to imitate")
    flow.step("hey play", "play", lambda: flow.program().get("playing") or
              (w.motions("get", {"name": name}).get("played") or None), "program/arm1 playing")
    played = flow.wait(lambda: not flow.program().get("playing") and
                       [p for p in w.motions("get", {"name": name})["played"] if p.get("on") == "sim"],
                       "the play to end", timeout=STEP_TIMEOUT_S + 2 * s.lap_s)
    flow.step("stop", "imitate", lambda: not flow.program().get("playing"), "back to imitate, nothing playing")
    p0, p1 = np.array(v0["points"]), np.array(v1["points"])
    t0 = v0["edits"][0]["start"] - w.hand_t0   # the recording's first sample, in video seconds
    t = np.array(v0["t"]) + t0
    on = (t >= s.trace_at) & (t <= s.trace_at + s.lap_s)
    r, r_axis = rmse(offsets(p0[on], dense))
    performed = w.motions("get", {"name": name, "performed": True}).get("performed", [])
    return {"program": name, "recorded_points": len(p0), "traced_points": int(on.sum()),
            "recorded_rmse_m": r, "recorded_rmse_axis_m": r_axis,
            "bigger_scale": centroid_scale(p0, p1), "bigger_centroid_moved_m":
                float(np.linalg.norm(p0.mean(axis=0) - p1.mean(axis=0))),
            "undo_exact": bool(np.array_equal(np.array(undone["points"]), p0)
                               and np.array_equal(np.array(undone["t"]), np.array(v0["t"]))),
            "played": played[-1], "performed": performed[-1] if performed else None, "recorded": p0}


def imitate_path(watch: Watch) -> list[list[float]]:
    """arm1's effector while it imitated the hand, before the recording."""
    out = []
    for _, mode, p in watch.paths[ROBOT]:
        if mode == "record":
            break
        if mode == "imitate":
            out.append(p)
    return out


def plot(path: Path, watch: Watch, recorded: np.ndarray, dense: np.ndarray, played: np.ndarray | None) -> None:
    """The arm's drawing plane (y, z), seen from behind the robot: imitate green, recorded red, played blue."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(-dense[:, 1] * 100, dense[:, 2] * 100, color="0.6", lw=4, alpha=0.5, label="the shape shown")
    imitated = np.array(imitate_path(watch))
    if len(imitated):
        ax.plot(-imitated[:, 1] * 100, imitated[:, 2] * 100, "g.-", ms=3, lw=0.8, label="imitate (arm1)")
    ax.plot(-recorded[:, 1] * 100, recorded[:, 2] * 100, "r-", lw=1.2, label="recorded program")
    if played is not None and len(played):
        ax.plot(-played[:, 1] * 100, played[:, 2] * 100, "b:", lw=1.2, label="played on arm1-sim")
    ax.set_xlabel("-y, cm (seen from behind the robot)")
    ax.set_ylabel("z, cm")
    ax.set_aspect("equal")
    # below the axes: inside, "best" still put it over the circle every path goes round
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    ax.set_title("sbd demo --press")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: Sequence[str] = ()) -> int:
    p = argparse.ArgumentParser(prog="sbd demo --press", description=__doc__.split("\n\n")[0])
    p.add_argument("--headless", action="store_true", help="no window (the demo never opens one: accepted)")
    p.add_argument("--out", default="out/press", help="where the report and the picture go (out/press)")
    p.add_argument("--commands", default="spoken", choices=("spoken", "typed"),
                   help="spoken: Festival WAVs through the recogniser; typed: the words as sbd command sends them")
    p.add_argument("--voice", default="slt", choices=("slt", "kal"), help="the scripted user's voice")
    p.add_argument("--cache", default="out/speech-cache", help="where the synthesised WAVs are kept")
    p.add_argument("--seed", type=int, default=3, help="the noise mixed into the speech")
    p.add_argument("--quick", action="store_true", help="a faster user (15 cm/s) and a 0.5 s countdown")
    a = p.parse_args([x for x in argv if x != "--press"])
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    script = QUICK[a.commands] if a.quick else Script()
    ws = WorkspaceMap()
    from services.tracker.hand_detect import Pinhole
    from services.tracker.hand_synthetic import render_hand_video

    _, positions, closed, dense = hand_script(script, ws)
    video = out / "hand.avi"
    size = QUICK_SIZE if a.quick else SIZE
    render_hand_video(video, Pinhole.from_fov(size, FOV_DEG), positions.tolist(), closed, FPS, size=size)
    # the picture's matplotlib loads meanwhile: the flow mostly waits on the real-time services
    threading.Thread(target=lambda: __import__("matplotlib.pyplot"), daemon=True).start()
    try:
        speaker = Speaker(a.commands, a.voice, Path(a.cache), a.seed)
    except RuntimeError as exc:
        print(f"sbd demo --press: {exc}", file=sys.stderr)
        return 2
    session = f"press-{int(time.time() * 1000) % 10 ** 8}"
    g = InProcessGraph(session)
    watch, flow = None, None
    try:
        specs = [*graph.arm_chain(ROBOT), *graph.arm_chain(TWIN, suffix="-sim"),
                 graph.motions(ROBOT, sim_robot=TWIN, data_dir=out / "data"),
                 graph.ui_buttons(BOX)]
        specs[-2].argv += ["--countdown", str(script.countdown_s)]
        specs[-1].argv += ["--home", "imitate", "--voice", "off"]
        for spec in specs:
            g.start(spec)
        watch = Watch(g.endpoint, session)
        flow = Flow(g, watch, speaker, script)
        tokens = {s.alive for s in specs}
        flow.wait(lambda: tokens <= set(watch.bus.alive(timeout=0.5)), "the services to come up", 60.0)
        flow.wait(lambda: flow.mode() == "imitate", "ui-buttons' mode imitate")
        # the hand last: its video plays in real time from the tracker's start
        g.start(graph.ServiceSpec("hand", ["run", "tracker", "--source", "hand", "--video", str(video),
                                           "--entity", HAND, "--robot", ROBOT], alive=("tracker", HAND)))
        print(f"sbd demo --press: {a.commands} commands, the hand video {video} ({script.end:.1f} s)", flush=True)
        result = run_flow(flow, dense)
    except (RuntimeError, TimeoutError) as exc:
        print(f"sbd demo --press: FAIL: {exc}; program/{ROBOT}: {watch.program.msg if watch else None}")
        (out / "report.json").write_text(json.dumps({"ok": False, "error": str(exc),
                                                     "steps": flow.steps if flow else []}, indent=2) + "\n")
        return 1
    finally:
        if watch is not None:
            watch.bus.close()
        g.close()
    played = np.array(result["performed"]["points"]) if result["performed"] else None
    plot(out / "press.png", watch, result.pop("recorded"), dense, played)
    imitated = imitate_path(watch)
    report = {"ok": True, "commands": a.commands, "voice": a.voice if a.commands == "spoken" else None,
              "script": {k: getattr(script, k) for k in ("shape", "speed_m_s", "trace_at", "countdown_s")},
              "steps": flow.steps, **{k: v for k, v in result.items() if k != "performed"},
              "performed_points": len(played) if played is not None else 0, "imitate_points": len(imitated),
              "picture": str(out / "press.png")}
    text = "\n".join([
        f"program {report['program']}: {report['recorded_points']} points recorded, {report['traced_points']} while "
        f"the circle was traced: RMSE {report['recorded_rmse_m'] * 100:.2f} cm against it",
        f"bigger: x{report['bigger_scale']:.4f} about the centroid (moved {report['bigger_centroid_moved_m']:.1e} m);"
        f" undo exact: {report['undo_exact']}",
        f"played on {TWIN}: complete {report['played'].get('complete')}, {report['performed_points']} points "
        f"performed; picture {report['picture']}"])
    problems = [what for what, bad in (
        ("bigger did not scale by 1.1", abs(report["bigger_scale"] - 1.1) > 1e-6),
        ("undo did not restore the recording", not report["undo_exact"]),
        ("the play did not complete", not report["played"].get("complete")),
        ("the circle was not recorded", report["traced_points"] < 10)) if bad]
    report["ok"], report["problems"] = not problems, problems
    (out / "report.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    (out / "report.txt").write_text(text + "\n")
    print(text)
    if problems:
        print("sbd demo --press: FAIL: " + "; ".join(problems))
    return 1 if problems else 0
