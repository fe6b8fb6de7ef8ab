"""``sbd bench press [--json]``: PRESS (seed 003) on a simulated user, through the whole chain on simulated time.

A seeded simulated user traces PRESS's three pre-drawn shapes — ``sbd bench ik``'s circle, square and triangle,
in the arm's y–z plane, centred in the workspace mapping's reachable box (common/workspace.py) — with a closed
glove in front of a synthetic 640×480 webcam: the hand tracker's marker detection and depth model
(services/tracker/hand.py's ``marker_message``) → its imitate/record follow rule and the workspace mapping
(``follow_target``; the modes from ui-buttons' ``TeachingMachine``) → the arm model at 40 Hz → the simulated SO-101
(``BodySim``) → the motions service's recording (``ProgramStore``: ``state.effector`` at the sim-arm's 10 Hz,
after the countdown) → the recorded version. Commands are speech audio: "hey record" and "stop" said by a
Festival voice, white noise mixed in, streamed in 0.1 s blocks (a microphone's) through the real recogniser.

The protocol is PRESS's: the user says "hey record", waits out the countdown, moves the effector toward the
green marker at the shape's start; when the effector is within 10 cm of it the marker traces the shape (one
lap at ``sbd bench ik``'s 5 cm/s); the user follows it as closely as they can and says "stop" after it
stopped. Figures:

- per shape, in fixed-depth and estimated-depth modes, the RMSE of the recorded trajectory (while the marker
  moved) against the pre-drawn shape: each sample's offset to the nearest point of the shape, Euclidean and per
  axis (x, y, z; robot base frame) — beside the simulated user's own noise floor, the same measure of the user's
  true hand path (mapped by the same workspace mapping) over the same time;
- ``hey_to_record_s``: from the start of "hey" (the endpointer's speech start) to the mode being ``record``
  (the rest of the utterance, the endpointer's decision, the decoding's CPU time; a phrase heard wrong is said
  again);
- recognition: speech (``sbd bench speech``'s corpus run through ``sbd.bench.speech.run``: by default its 25
  phrases and its 20 held-out sentences by both voices at speed 1, part of its held-out ``test`` split;
  ``--speech-from FILE`` takes a saved ``sbd bench speech --json`` instead) and signs (the simulated signer of
  hand_synthetic: 3 taught examples per word, 6 held out per word streamed through the live recogniser; random
  movement streamed through it for the false signs); ``false_per_min`` is the two sources' sum: both listen at
  once;
- hand→effector latency: from a frame's capture to the kinematics' tick whose command carries its target (the
  frame's processing — detection, mapping — and the solve as thread CPU time, plus the wait for the 40 Hz
  tick on the simulated clock), as ``sbd bench imitation`` counts it.

Goals (FAIL and exit 1 when one is missed): RMSE ≤ 1.5× the noise floor and < 4.7 cm (PRESS's fixed-depth
mean) on every shape and mode; recognition ≥ 95 % (speech and signs) with ≤ 0.5 false commands per minute;
latency p99 ≤ 50 ms. ``--json`` prints ``{"shapes": {shape: {"fixed_depth": {"rmse_m", "rmse_axis_m", ...},
"estimated_depth": {...}}}, "noise_floor_m", "recognition": {"speech", "signs"}, "false_per_min",
"hey_to_record_s", "latency_ms": {"p50", "p99"}, ...}`` as its last line.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from bodies import load_body
from common.timing import percentiles_ms
from common.workspace import WorkspaceMap
from services.devices.sim.body_service import STATE_PERIOD_S
from services.kinematics.arm import ArmModel, ArmProfile
from services.motions.store import ProgramStore
from services.tracker.color_detect import parse_hsv_range
from services.tracker.hand import HAND_SIZE, follow_target, marker_message
from services.tracker.hand_detect import DepthModel, MarkerSettings, Pinhole
from services.tracker import hand_synthetic as hs
from services.tracker.synthetic import floor_image
from services.ui_buttons.machine import MachineConfig, SetMode, TeachingMachine
from sbd.bench.ik import RATE_HZ, SPEED_M_S, _arm_at_start, drive_arm, shapes

FPS = 30.0
SIZE = (640, 480)
FOV_DEG = 60.0            # the hand tracker's default --fov (an uncalibrated webcam)
FIXED_DEPTH_M = 0.6       # the hand tracker's default --fixed-depth
START_WITHIN_M = 0.10     # PRESS: the marker starts when the effector is within 10 cm of it
COUNTDOWN_S = 3.0         # the motions service's default --countdown (PRESS's)
BLOCK_S = 0.1             # audio block, as services/ui_buttons/speech.microphone reads one
SNR_DB = 20.0             # as sbd bench speech
MODES = {"fixed_depth": "fixed", "estimated_depth": "estimated"}
MAX_FLOOR_RATIO, MAX_RMSE_M = 1.5, 0.047
MIN_RECOGNITION, MAX_FALSE_PER_MIN, MAX_P99_MS = 0.95, 0.5, 50.0


@dataclass(frozen=True)
class User:
    """The simulated user (our choice, from how a person tracks a moving target by hand): the hand follows the
    marker as a first-order lag (``tau_s``, at most ``max_speed`` m/s), wanders slowly in the plane it draws in,
    trembles, and drifts toward and away from the camera (the fixed depth ignores that drift; the estimated
    depth sees it). Noise as Ornstein–Uhlenbeck processes, camera frame, metres."""

    tau_s: float = 0.2
    max_speed: float = 0.6
    wander_m: float = 0.008
    wander_s: float = 1.0
    tremor_m: float = 0.0015
    tremor_s: float = 0.05
    depth_m: float = 0.02
    depth_s: float = 2.0
    reaction_s: float = 0.5     # from the marker stopping to the user starting to say "stop"
    say_record_at_s: float = 1.0


class _Ou:
    """One Ornstein–Uhlenbeck process per axis, stepped at a fixed ``dt``."""

    def __init__(self, sigma: np.ndarray, tau: np.ndarray, dt: float, rng: np.random.Generator) -> None:
        self.a = np.exp(-dt / tau)
        self.b = sigma * np.sqrt(1 - self.a ** 2)
        self.rng = rng
        self.x = rng.normal(0.0, 1.0, len(sigma)) * sigma

    def step(self) -> np.ndarray:
        self.x = self.a * self.x + self.b * self.rng.normal(0.0, 1.0, len(self.x))
        return self.x


# -- spoken commands ---------------------------------------------------------------------------------------

@dataclass
class Spoken:
    """A command phrase as the chain hears it: the seconds from its speech start to the decision, per try."""

    word: str
    latency_s: float           # start of the phrase said right to its decision (the tries before not counted)
    total_s: float             # from the first try's start: the tries heard wrong, said again, counted
    tries: int
    heard: list[list[str]]     # what each try was heard as


def speak(text: str, word: str, voice: str, cache: Path, rng: np.random.Generator, recogniser,
          tries: int = 3, pause_s: float = 1.0) -> Spoken:
    """Say ``text`` with ``voice`` (noise at ``SNR_DB``) into ``recogniser`` in microphone blocks until it is
    heard as ``word`` (at most ``tries`` times, a ``pause_s`` pause between)."""
    from services.ui_buttons.speech import RATE, mix_noise, read_wav, synthesise

    (path,) = synthesise([(text, voice, 1.0)], cache)
    pcm = read_wav(path)
    block = int(BLOCK_S * RATE)
    heard_all: list[list[str]] = []
    spent = 0.0
    for k in range(tries):
        audio = mix_noise(pcm, SNR_DB, rng)
        fed = 0

        def blocks():
            nonlocal fed
            for i in range(0, len(audio), block):
                fed = i + block
                yield audio[i:i + block]

        got, latency = [], None
        it = recogniser.stream(blocks())
        while True:
            c0 = time.thread_time()
            try:
                h = next(it)
            except StopIteration:
                break
            decode = time.thread_time() - c0   # the utterance's decoding (the endpointer's share is tiny)
            if h.command is not None:
                got.append(h.command.word)
                if h.command.word == word and latency is None:
                    latency = min(fed, len(audio)) / RATE - h.start_s + decode
        heard_all.append(got)
        if latency is not None:
            return Spoken(word, latency, spent + latency, k + 1, heard_all)
        spent += len(audio) / RATE + pause_s
    raise RuntimeError(f"{text!r} was not heard as {word!r} in {tries} tries: heard {heard_all}")


def typed(word: str) -> Spoken:
    """A command without audio (no Festival here): decided at once."""
    return Spoken(word, 0.0, 0.0, 1, [[word]])


# -- one trace -----------------------------------------------------------------------------------------------

class Chain:
    """The parts built once: body, arm model, camera, detector, workspace mapping."""

    def __init__(self) -> None:
        self.body = load_body("so101")
        self.model = ArmModel(ArmProfile(body=self.body))
        self.camera = Pinhole.from_fov(SIZE, FOV_DEG)
        self.background = floor_image(SIZE, 0)
        self.settings = MarkerSettings(parse_hsv_range(hs.GLOVE_HSV, "glove"))
        self.workspace = WorkspaceMap()
        self.centre = (self.workspace.robot_low + self.workspace.robot_high) / 2


def reference(shape: Callable[[float], np.ndarray], centre: np.ndarray, step_m: float, perimeter: float) -> np.ndarray:
    """The pre-drawn shape in the robot's y–z plane through ``centre``, sampled every ``step_m`` or closer."""
    n = max(16, int(math.ceil(perimeter / step_m)))
    return np.array([centre + np.array([0.0, *shape(k / n)]) for k in range(n + 1)])


def offsets(points: np.ndarray, dense: np.ndarray) -> np.ndarray:
    """Each point's offset (n, 3) from the nearest of the ``dense`` reference samples."""
    d2 = ((points[:, None, :] - dense[None]) ** 2).sum(-1)
    return points - dense[d2.argmin(axis=1)]


def rmse(off: np.ndarray) -> tuple[float, list[float]]:
    if len(off) == 0:
        return float("nan"), [float("nan")] * 3
    return float(np.sqrt(np.mean(np.sum(off ** 2, axis=1)))), [float(v) for v in np.sqrt(np.mean(off ** 2, axis=0))]


def trace(chain: Chain, shape: Callable[[float], np.ndarray], perimeter: float, depth_mode: str, user: User,
          record: Spoken, stop: Spoken, seed: int, countdown_s: float, data_dir: Path, fps: float = FPS) -> dict:
    """One tracing of one shape in one depth mode; returns the RMSEs, the noise floor and the latencies."""
    dt_frame, dt_tick = 1.0 / fps, 1.0 / RATE_HZ
    ws, model = chain.workspace, chain.model
    depth = DepthModel(depth_mode, FIXED_DEPTH_M, HAND_SIZE["marker"])
    centre = chain.centre
    dense = reference(shape, centre, 0.0005, perimeter)
    start = dense[0]
    lap_s = perimeter / SPEED_M_S
    rng = np.random.default_rng(seed)
    wander = _Ou(np.array([user.wander_m, user.wander_m, 0.0]), np.array([user.wander_s, user.wander_s, 1.0]),
                 dt_frame, rng)
    tremor = _Ou(np.full(3, user.tremor_m), np.full(3, user.tremor_s), dt_frame, rng)
    drift = _Ou(np.array([0.0, 0.0, user.depth_m]), np.array([1.0, 1.0, user.depth_s]), dt_frame, rng)
    rest = centre + np.array([0.0, -0.05, -0.08])         # the hand at rest, 13 cm from a shape's start (ours)
    hand = np.array(ws.to_camera(rest))                   # the hand's intended position (before noise), camera
    machine = TeachingMachine(MachineConfig(home="imitate"))
    mode = machine.mode
    sim = _arm_at_start(chain.body)
    model.reset()
    store = ProgramStore(data_dir, fsync_s=3600.0)        # the recording's fsyncs are no part of the chain
    recording = None
    record_from = math.inf
    t_record = user.say_record_at_s + record.total_s
    t_marker0 = t_marker1 = t_stop = math.inf
    goal = None
    pending: list[tuple[float, float]] = []               # (frame t, its processing s) awaiting a tick's command
    latency: list[float] = []
    truth_t, truth_p = [], []
    next_tick, next_state = dt_tick, 0.0
    version = None
    t = 0.0
    for k in range(int(600 * fps)):
        t = k * dt_frame
        while next_tick <= t + 1e-9:                      # the kinematics' (and the arm's) ticks before this frame
            if goal is not None:
                solve = drive_arm(model, sim, goal, dt_tick)
                for ft, cs in [f for f in pending if f[0] + f[1] <= next_tick]:
                    latency.append(next_tick - ft + solve)
                pending = [f for f in pending if f[0] + f[1] > next_tick]
            sim.step(dt_tick)
            if next_tick >= next_state:                   # state/<robot> at the sim-arm's rate, recorded after
                next_state += STATE_PERIOD_S              # the countdown (the motions service's _on_sample)
                effector = sim.effector()
                if recording is not None and next_tick >= record_from:
                    recording.append(next_tick, effector, time.time())
            next_tick += dt_tick
        effector = np.array(sim.effector())
        # the commands, at the times the recogniser decided them (the machine owns the mode, as ui-buttons)
        word = ("record" if recording is None and version is None and t >= t_record else
                "stop" if recording is not None and t >= t_stop else None)
        if word is not None:
            for effect in machine.command(word, t):
                if isinstance(effect, SetMode):
                    mode = effect.mode
            if mode == "record" and recording is None:      # the motions service follows the mode
                recording = store.start_recording("effector", "base", None, time.time())
                record_from = t + countdown_s
            elif mode != "record" and recording is not None:
                version = recording.finish(time.time())
                recording = None
        if version is not None and t >= t_stop + 0.5:
            break
        # the marker, and the user following it
        if math.isinf(t_marker0) and t >= record_from and np.linalg.norm(effector - start) <= START_WITHIN_M:
            t_marker0, t_marker1 = t, t + lap_s
            t_stop = t_marker1 + user.reaction_s + stop.total_s
        if t < record_from:   # the user waits for the countdown at rest
            marker = rest
        elif t < t_marker0:
            marker = start
        else:
            marker = centre + np.array([0.0, *shape(min(1.0, (t - t_marker0) / lap_s))])
        want = np.array(ws.to_camera(marker))
        step = (want - hand) * (1.0 - math.exp(-dt_frame / user.tau_s))
        speed = np.linalg.norm(step) / dt_frame
        hand = hand + (step * (user.max_speed / speed) if speed > user.max_speed else step)
        true = hand + wander.step() + tremor.step() + drift.step()
        if t_marker0 <= t <= t_marker1:
            truth_t.append(t)
            truth_p.append(ws.to_robot(true))
        # the frame, and the tracker on it
        frame = chain.background.copy()
        hs.draw_hand(frame, chain.camera, true, closed=True)
        c0 = time.thread_time()   # the tracker's work on the frame (HandTracker.process)
        msg = marker_message(frame, t, chain.settings, chain.camera, depth)
        target = follow_target(msg, mode, ws) if msg is not None and all(np.isfinite(msg["position"])) else None
        if target is not None:
            goal = target
            pending.append((t, time.thread_time() - c0))
    if version is None:
        raise RuntimeError(f"the trace did not end (t {t:.1f} s, mode {mode}, marker from {t_marker0:.1f} s)")
    prog = version.program
    rec_t = prog.t + prog.edits[0]["start"]
    on = (rec_t >= t_marker0) & (rec_t <= t_marker1)
    rec_off = offsets(prog.points[on], dense)
    floor_off = offsets(np.array(truth_p), dense)
    r, r_axis = rmse(rec_off)
    f, f_axis = rmse(floor_off)
    return {"rmse_m": r, "rmse_axis_m": r_axis, "noise_floor_m": f, "noise_floor_axis_m": f_axis,
            "samples": int(on.sum()), "recorded": len(prog.t), "marker_start_s": t_marker0 - t_record,
            "latency_s": latency}


# -- recognition ---------------------------------------------------------------------------------------------

def sign_recognition(seed: int, per_word: int = 3, held_out: int = 6, noise_min: float = 2.0) -> dict:
    """The sign recogniser on the simulated signer: held-out examples (of every taught word) right through the live
    recogniser (``accuracy``; the nearest-neighbour classifier alone: ``classifier_accuracy``), and the signs the
    live recogniser finds in ``noise_min`` minutes of random movement (10 s stretches, the hand lost 0.5 s
    between, so each starts afresh)."""
    from services.ui_buttons.signs import Example, SignClassifier, SignRecogniser

    rng = np.random.default_rng(seed)
    words = list(hs.SIGN_MOVES) + list(hs.SIGN_SHAPES)

    def example(word: str) -> Example:
        t, frames = hs.signed(word, rng)
        return Example(word, word in hs.SIGN_SHAPES, [v - t[0] for v in t], frames)

    classifier = SignClassifier([example(w) for w in words for _ in range(per_word)])
    held = [(w, classifier.classify_example(example(w)).word) for w in words for _ in range(held_out)]
    rec = SignRecogniser(classifier)
    # the held-out signs again, made live: each streamed through the recogniser (its hold, windows and refractory
    # time), the hand resting where the sign ended for 0.3 s (the recogniser looks every 0.1 s: a sign's last
    # frame need not be a look), then out of view for 2 s; right if it gives exactly its word
    live, t = [], 0.0
    for w in words:
        for _ in range(held_out):
            ex, got = example(w), []
            rest = [ex.t[-1] + k / hs.SIGNER_FPS for k in range(1, int(0.3 * hs.SIGNER_FPS) + 1)]
            for ti, f in [*zip(ex.t, ex.frames), *((r, ex.frames[-1]) for r in rest)]:
                rec.add(t + ti, f)
                if (m := rec.step(t + ti)) is not None:
                    got.append(m.word)
            live.append((w, got))
            t += rest[-1] + 2.0
    rec = SignRecogniser(classifier)
    false, t = [], 0.0
    while t < noise_min * 60.0:
        for ti, f in zip(*hs.wander(min(10.0, noise_min * 60.0 - t), rng, t)):
            rec.add(ti, f)
            if (m := rec.step(ti)) is not None:
                false.append(m.word)
        t += 10.5
    live_right = sum(got == [w] for w, got in live)
    return {"accuracy": live_right / len(live), "held_out": len(live), "right": live_right,
            "wrong": [[w, got] for w, got in live if got != [w]],
            "classifier_accuracy": sum(w == got for w, got in held) / len(held),
            "classifier_wrong": [[w, g] for w, g in held if w != g],
            "false_commands": len(false), "false": false, "noise_minutes": noise_min,
            "false_per_min": len(false) / noise_min, "taught_per_word": per_word, "words": words}


def speech_recognition(a: argparse.Namespace) -> dict | None:
    """``sbd bench speech``'s figures: from ``--speech-from`` or run on the chosen part of its corpus."""
    from sbd.bench import speech as sb

    if a.speech_from:
        r = json.loads(Path(a.speech_from).read_text().strip().splitlines()[-1])
        return {k: r[k] for k in ("accuracy", "phrases", "right", "false_commands", "false_per_min",
                                  "non_command_minutes", "per_voice") if k in r} | {"source": a.speech_from}
    from services.ui_buttons.speech import SpeechConfig, festival_available

    if not festival_available():
        return None
    voices = tuple(a.speech_voices.split(","))
    speeds = tuple(float(s) for s in a.speech_speeds.split(","))
    words = set(a.speech_words.split(",")) if a.speech_words else None
    sentences = sb.HELD_OUT_SENTENCES[:a.speech_sentences]  # held out (sbd.bench.speech.SPLITS), as speed 1 is
    r = sb.run(Path(a.cache), SNR_DB, a.seed, SpeechConfig(), words, sentences, voices, speeds)
    return {k: r[k] for k in ("accuracy", "phrases", "right", "false_commands", "false_per_min",
                              "non_command_minutes", "per_voice", "wrong", "false", "recognise_s")} \
        | {"source": f"sbd.bench.speech.run voices {','.join(voices)} speeds {a.speech_speeds}"}


# -- the bench -------------------------------------------------------------------------------------------------

def run_bench(a: argparse.Namespace) -> dict:
    from services.ui_buttons.speech import festival_available

    chain, user = Chain(), User()
    all_shapes = shapes()
    names = [s for s in a.shapes.split(",") if s]
    cache = Path(a.cache)
    rng = np.random.default_rng(a.seed)
    if a.commands == "spoken" and festival_available((a.voice,)):
        from services.ui_buttons.speech import Recogniser

        recogniser = Recogniser()
        record, stop = (speak("hey record", "record", a.voice, cache, rng, recogniser),
                        speak("stop", "stop", a.voice, cache, rng, recogniser))
        commands = f"spoken ({a.voice}, {SNR_DB:g} dB SNR)"
    else:
        record, stop = typed("record"), typed("stop")
        commands = "typed" + (" (no Festival voice here)" if a.commands == "spoken" else "")
    out: dict = {}
    latency: list[float] = []
    with tempfile.TemporaryDirectory(prefix="sbd-press-") as tmp:
        for j, name in enumerate(names):
            shape, perimeter = all_shapes[name]
            out[name] = {}
            for mode_key, depth_mode in MODES.items():
                r = trace(chain, shape, perimeter, depth_mode, user, record, stop, a.seed * 100 + j, a.countdown,
                          Path(tmp) / f"{name}-{depth_mode}", a.fps)
                latency += r.pop("latency_s")
                out[name][mode_key] = {k: (round(v, 6) if isinstance(v, float) else
                                           [round(x, 6) for x in v] if isinstance(v, list) else v)
                                       for k, v in r.items()}
    lat = percentiles_ms(latency)
    speech = speech_recognition(a)
    signs = sign_recognition(a.seed, held_out=a.sign_held_out, noise_min=a.sign_noise_min)
    floors = [m["noise_floor_m"] for s in out.values() for m in s.values()]
    false_speech = speech["false_per_min"] if speech else float("nan")
    result = {"shapes": out, "noise_floor_m": round(float(np.mean(floors)), 6),
              "recognition": {"speech": speech["accuracy"] if speech else None, "signs": signs["accuracy"]},
              "false_per_min": round((false_speech if speech else 0.0) + signs["false_per_min"], 4),
              "false_per_min_by_source": {"speech": false_speech if speech else None,
                                          "signs": signs["false_per_min"]},
              "hey_to_record_s": round(record.total_s, 4),
              "latency_ms": {"p50": lat["p50_ms"], "p99": lat["p99_ms"]},
              "commands": commands, "countdown_s": a.countdown,
              "spoken": {s.word: {"latency_s": round(s.latency_s, 4), "tries": s.tries, "heard": s.heard}
                         for s in (record, stop)},
              "speech": speech, "signs": signs, "user": asdict(user),
              "rate_hz": RATE_HZ, "fps": a.fps, "speed_m_s": SPEED_M_S, "seed": a.seed,
              "load": round(os.getloadavg()[0], 2), "cores": os.cpu_count()}
    return result


def goals(r: dict) -> list[tuple[str, bool]]:
    out = []
    for name, modes in r["shapes"].items():
        for mode, m in modes.items():
            limit = min(MAX_FLOOR_RATIO * m["noise_floor_m"], MAX_RMSE_M)
            out.append((f"{name} {mode}: RMSE {m['rmse_m'] * 100:.2f} cm <= 1.5 x noise floor "
                        f"{m['noise_floor_m'] * 100:.2f} cm and < {MAX_RMSE_M * 100:g} cm",
                        m["rmse_m"] <= limit and m["rmse_m"] < MAX_RMSE_M))
    rec = r["recognition"]
    if rec["speech"] is None:
        out.append(("speech recognition: not measured (no Festival voices)", False))
    else:
        out.append((f"speech recognition {rec['speech'] * 100:.1f} % >= {MIN_RECOGNITION * 100:g} %",
                    rec["speech"] >= MIN_RECOGNITION))
    out.append((f"sign recognition {rec['signs'] * 100:.1f} % >= {MIN_RECOGNITION * 100:g} %",
                rec["signs"] >= MIN_RECOGNITION))
    out.append((f"false commands {r['false_per_min']:.2f} / min (speech + signs) <= {MAX_FALSE_PER_MIN:g}",
                r["false_per_min"] <= MAX_FALSE_PER_MIN))
    out.append((f"hand -> effector latency p99 {r['latency_ms']['p99']:.1f} ms <= {MAX_P99_MS:g} ms",
                r["latency_ms"]["p99"] <= MAX_P99_MS))
    return out


def format_report(r: dict) -> str:
    lines = [f"press: a simulated user traces {len(r['shapes'])} shapes with a glove at {r['fps']:g} fps "
             f"(synthetic {SIZE[0]}x{SIZE[1]} webcam), SO-101 at {r['rate_hz']:g} Hz on simulated time, marker at "
             f"{r['speed_m_s'] * 100:g} cm/s; commands {r['commands']}; load {r['load']:g} on {r['cores']} cores"]
    for name, modes in r["shapes"].items():
        for mode, m in modes.items():
            axis = " ".join(f"{v * 100:.2f}" for v in m["rmse_axis_m"])
            faxis = " ".join(f"{v * 100:.2f}" for v in m["noise_floor_axis_m"])
            lines.append(f"  {name:8s} {mode:15s} RMSE {m['rmse_m'] * 100:5.2f} cm (x y z {axis})   user's noise "
                         f"floor {m['noise_floor_m'] * 100:5.2f} cm (x y z {faxis})   {m['samples']} samples")
    sp = r["spoken"]
    lines.append(f"  hey -> record {r['hey_to_record_s']:.2f} s (tries {sp['record']['tries']}); stop decided "
                 f"{sp['stop']['latency_s']:.2f} s after its start; then a {r['countdown_s']:g} s countdown")
    s, g = r["speech"], r["signs"]
    if s is None:
        lines.append("  speech recognition: not measured (needs festival, festvox-us-slt-hts, festvox-kallpc16k)")
    else:
        lines.append(f"  speech: {s['right']}/{s['phrases']} = {s['accuracy'] * 100:.1f} % heard right, "
                     f"{s['false_commands']} false in {s['non_command_minutes']:.2f} min = {s['false_per_min']:.2f}"
                     f" / min ({s['source']}; thresholds chosen on sbd bench speech's tune split)")
    lines.append(f"  signs: {g['right']}/{g['held_out']} = {g['accuracy'] * 100:.1f} % held-out signs right live "
                 f"({g['taught_per_word']} taught per word), {g['false_commands']} false in {g['noise_minutes']:g} "
                 f"min of random movement = {g['false_per_min']:.2f} / min")
    lines.append(f"  latency hand -> effector command: p50 {r['latency_ms']['p50']:.1f} ms  p99 "
                 f"{r['latency_ms']['p99']:.1f} ms (frame processing and solve CPU + the wait for the 40 Hz tick)")
    lines += [f"  goal: {what}: {'ok' if met else 'FAIL'}" for what, met in goals(r)]
    return "\n".join(lines)


def parser(prog: str = "sbd bench press") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("--shapes", default="circle,square,triangle", help="shapes traced (circle,square,triangle)")
    p.add_argument("--seed", type=int, default=3, help="the user, the noise, the signer (default 3)")
    p.add_argument("--commands", default="spoken", choices=("spoken", "typed"),
                   help="the chain's record and stop: Festival audio through the recogniser (typed without Festival)")
    p.add_argument("--voice", default="slt", choices=("slt", "kal"), help="the voice of the chain's commands")
    p.add_argument("--countdown", type=float, default=COUNTDOWN_S, help="s between record and its first sample")
    p.add_argument("--cache", default="out/speech-cache", help="where the synthesised WAVs are kept")
    p.add_argument("--speech-from", metavar="FILE", help="take the speech figures from a saved "
                                                       "`sbd bench speech --json` output instead of running them")
    p.add_argument("--speech-voices", default="slt,kal", help="voices of the speech figures (slt,kal)")
    p.add_argument("--speech-speeds", default="1.0", help="speeds of the speech figures (1.0; sbd bench speech: "
                                                          "0.9,1,1.1)")
    p.add_argument("--speech-words", default="", help="only these command words (default: all 25)")
    p.add_argument("--speech-sentences", type=int, default=20, help="how many of the 20 non-command sentences")
    p.add_argument("--fps", type=float, default=FPS, help="the webcam's frame rate (default 30)")
    p.add_argument("--sign-held-out", type=int, default=6, help="held-out examples per sign word (default 6)")
    p.add_argument("--sign-noise-min", type=float, default=2.0, help="minutes of random movement for false signs")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object, last")
    return p


def main(argv: Sequence[str] = ()) -> int:
    p = parser()
    a = p.parse_args(list(argv))
    unknown = [s for s in a.shapes.split(",") if s and s not in shapes()]
    if unknown or not a.shapes.strip(","):
        p.error(f"--shapes: unknown {unknown[0]!r}; known: circle, square, triangle" if unknown else "--shapes: none")
    r = run_bench(a)
    failed = [what for what, met in goals(r) if not met]
    print(format_report(r))
    if failed:
        print("sbd bench press: FAIL")
    if a.json:
        print(json.dumps({**r, "goals_failed": failed}))
    return 1 if failed else 0


if __name__ == "__main__":
    import sys
    raise SystemExit(main(sys.argv[1:]))
