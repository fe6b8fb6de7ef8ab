"""``sbd run imitate`` on the bus (docs/IMITATION.md §3): in ``imitate`` each frame of markers becomes a target at
once, carrying the frame's time; leaving the mode learns the demonstration through the motions service (a program,
its ``smooth`` edit, the library); ``record`` learns without moving; the ``rehearse`` op predicts a stored program;
bad ``points`` messages are counted and ignored. Then the whole chain: a synthetic video → the body-marker tracker
→ imitate → kinematics → the simulated arm."""
import time

import numpy as np
import pytest

from common.config import parse
from services.devices.sim.body_service import SimArmOptions, SimArmService
from services.kinematics.imitation.correspondence import Correspondence
from services.kinematics.imitation.service import ImitateOptions, ImitateService
from services.kinematics.service import KinematicsOptions, KinematicsService
from services.motions.service import MotionsOptions, MotionsService
from services.tracker import body_synthetic as bs
from services.tracker.body_markers import BODY_PARTS, BodyColorOptions, BodyColorTracker
from services.tracker.floor import save_calibration
from services.tracker.synthetic import write_video
from support import Collector, put_raw, wait_for, wait_status


def frames_of(letter, fps=30.0, **kw):
    demo = bs.Demonstration(letter, hold=0.1, **kw)
    return [{n: [*p, 0.0] for n, p in demo.markers(i / fps).items()} for i in range(int(demo.total * fps))]


def play(points, frames, fps=30.0):
    """Publish frames as a camera would: stamped and sent at their times. Returns the stamps."""
    t0 = time.time()
    stamps = []
    for i, pts in enumerate(frames):
        t = t0 + i / fps
        time.sleep(max(0.0, t - time.time()))
        points.put({"t": t, "points": pts})
        stamps.append(t)
    return stamps


def start(serve, buses, tmp_path):
    motions = serve(MotionsService(parse(MotionsOptions, ["--robot", "arm1", "--data-dir", str(tmp_path / "m"),
                                                          "--countdown", "0"])))
    # --stale 2: a loaded test machine may deliver a frame late; the stale frame is not what this tests
    imitate = serve(ImitateService(parse(ImitateOptions, ["--robot", "arm1", "--entity", "demonstrator",
                                                          "--stale", "2"])))
    bus = buses([motions.endpoint, imitate.endpoint])
    wait_status(bus, "motions", "arm1")
    wait_status(bus, "imitate", "arm1")
    return bus, imitate.service


def learnt(bus, n):
    """The imitate service's status once it learnt ``n`` demonstrations (a failed learning fails at once)."""
    def ask():
        s = wait_status(bus, "imitate", "arm1")
        assert s["learn_failed"] == 0 and s["too_short"] == 0, s
        return s if len(s["learnt"]) >= n else None
    return wait_for(ask, 45, f"{n} demonstrations learnt")


def set_mode(bus, services, mode):
    pub = bus.publisher("mode")
    wait_for(lambda: pub.matched, 5, "the services follow mode")
    pub.put({"t": time.time(), "mode": mode})
    wait_for(lambda: all(s.mode == mode for s in services), 5, f"mode {mode}")


def test_imitate_targets_each_frame_then_learns_it_and_record_learns_without_moving(serve, buses, tmp_path):
    bus, imitate = start(serve, buses, tmp_path)
    followers = [imitate]
    targets = Collector()
    bus.subscribe("target", targets, "arm1")
    points = bus.publisher("points", "demonstrator")
    set_mode(bus, followers, "imitate")
    expected = Correspondence()
    frames = frames_of("e", duration=0.6)
    stamps = play(points, frames)
    sent = [(t, expected.update(t, pts).position) for t, pts in zip(stamps, frames)]
    put_raw(bus, bus.keys.points("demonstrator"), b"\x93not a map")           # a bad message: counted, ignored
    points.put({"t": sent[0][0] - 5.0, "points": frames_of("e")[0]})           # an old frame: ignored
    got = targets.wait(len(sent), 5)
    assert [m["cause_t"] for m in got] == [t for t, _ in sent]
    for msg, (_, position) in zip(got, sent):
        assert msg["kind"] == "effector" and np.allclose(msg["position"], position, atol=1e-9)
    status = wait_for(lambda: (s := wait_status(bus, "imitate", "arm1")) and s["out_of_order"] == 1 and s, 5,
                      "the old frame counted")
    assert status["targets"] == len(sent) and status["recording"] == len(sent)
    assert status["rejected"].get(bus.keys.points("demonstrator"), 0) == 1
    set_mode(bus, followers, "idle")
    status = learnt(bus, 1)
    first = status["learnt"][0]
    assert first["action"] == "add" and first["frames"] == len(sent) and first["rehearsal"]["reachable"]
    assert first["smoothing"] in ("smooth", "resample, smooth")
    program = bus.call(bus.keys.srv("motions", "arm1", "get"), {"name": first["program"]})
    assert [e["edit"] for e in program["program"]["edits"]][-1] == "smooth"
    # rehearse the stored program: predicted, without a target sent
    targets.clear()
    reply = bus.call(bus.keys.srv("imitate", "arm1", "rehearse"), {"name": first["program"]}, timeout=10)
    assert reply["reachable"] and reply["name"] == first["program"] and len(reply["predicted"]) == len(reply["t"])
    assert reply["max_error_m"] < 0.5 and targets.messages == []
    # record: the same letter learnt again without a target, merged into the movement it repeats
    set_mode(bus, followers, "record")
    again = play(points, frames_of("e", duration=0.6, size=0.24))
    # every frame in before the recording ends (a loaded machine delivers the last ones late: a cut path is a
    # different movement)
    wait_for(lambda: wait_status(bus, "imitate", "arm1")["recording"] == len(again), 5, "every frame recorded")
    set_mode(bus, followers, "idle")
    status = learnt(bus, 2)
    second = status["learnt"][1]
    assert targets.messages == []
    assert (second["action"], second["movement"], second["count"]) == ("update", first["movement"], 2)
    assert wait_status(bus, "motions", "arm1")["library"] == 1


def test_rehearse_op_reports_an_unreachable_path_and_refuses_a_bad_one(serve, buses, tmp_path):
    bus, _ = start(serve, buses, tmp_path)
    key = bus.keys.srv("imitate", "arm1", "rehearse")
    reply = bus.call(key, {"t": [0.0, 1.0, 2.0], "points": [[0.22, 0.0, 0.15], [0.9, 0.0, 0.2], [0.22, 0.0, 0.15]]},
                     timeout=10)
    assert not reply["reachable"] and reply["unreachable"][0][2] > 0.3 and reply["name"] is None
    with pytest.raises(RuntimeError, match="t:"):
        bus.call(key, {"t": [0.0, 0.0], "points": [[0.2, 0, 0.1], [0.2, 0, 0.1]]}, timeout=10)


@pytest.mark.slow
def test_the_whole_chain_from_a_video_to_the_arm(serve, buses, tmp_path):
    """Video → tracker --body → imitate → kinematics --model arm → sim-arm, all on the bus."""
    camera = bs.PlaneCamera()
    demo = bs.Demonstration("o", duration=2.0, hold=0.3)
    video = tmp_path / "o.avi"
    write_video(video, (f for _, f, _ in bs.frames(demo, camera, 30.0, seed=2)), 30.0)
    save_calibration(camera.calibration(), tmp_path / "plane.json")
    arm = serve(SimArmService(parse(SimArmOptions, ["--driver", "sim-arm", "--robot", "arm1"])))
    kin = serve(KinematicsService(parse(KinematicsOptions, ["--robot", "arm1", "--model", "arm"])))
    imitate = serve(ImitateService(parse(ImitateOptions, ["--robot", "arm1", "--no-learn", "--stale", "2"])))
    bus = buses([arm.endpoint, kin.endpoint, imitate.endpoint])
    for service in ("device", "kinematics", "imitate"):
        wait_status(bus, service, "arm1")
    cmds, states, targets = Collector(), Collector(), Collector()
    bus.subscribe("cmd", cmds, "arm1")
    bus.subscribe("state", states, "arm1")
    bus.subscribe("target", targets, "arm1")
    set_mode(bus, [kin.service, imitate.service, arm.service], "imitate")
    tracker = serve(BodyColorTracker(parse(BodyColorOptions, [
        "--source", "color", "--camera", str(video), "--calibration", str(tmp_path / "plane.json"),
        "--body", ",".join(BODY_PARTS)])))
    bus2 = buses([tracker.endpoint, imitate.endpoint])
    wait_for(lambda: (s := wait_status(bus2, "tracker", "demonstrator")) and s["eof"], 20, "the video played")
    wait_for(lambda: len(targets.items) > 0.9 * demo.total * 30, 5, "a target a frame")
    last = targets.messages[-1]["position"]
    # the arm comes to the last target (the demonstrator holds still at the end)
    wait_for(lambda: np.linalg.norm(np.subtract(states.messages[-1]["effector"], last)) < 0.003, 5, "the arm there")
    caused = [(when, m["cause_t"]) for when, _, m in cmds.items if "cause_t" in m]
    assert len(caused) > 30
    # frame capture -> joint command received here (same clock): the tick of the kinematics and the bus included
    lat = sorted(time.time() - time.monotonic() + when - cause for when, cause in caused)
    print(f"frame -> command latency on the bus: p50 {lat[len(lat) // 2] * 1e3:.1f} ms, "
          f"p99 {lat[int(0.99 * (len(lat) - 1))] * 1e3:.1f} ms over {len(lat)} commands")
    assert lat[len(lat) // 2] < 0.1
