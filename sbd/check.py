"""``sbd up --profile P --check``: is this lab ready to run profile P? Without starting the graph, for the commands
``sbd up`` would run here (compose's ``devices`` and ``ports`` mapped to the host's, docs in ``sbd.compose``):

- every command parses as its service (a wrong option is named);
- every device path exists, and each device service *opens* its device with its own driver (the Create's Start
  and sensor stream, the box's HELLO), then closes it again; the box has the buttons the teaching needs;
- every camera tracker opens its camera and reads a frame; its floor calibration loads and fits the frame's size;
  an ArUco tracker says which of its entities' markers it sees now (one out of view is a warning: the person may
  not be there yet);
- the graph is whole: every pose a kinematics or a matcher steers by has a publisher in the profile, every robot
  has a device, and a robot's device and kinematics read one body description;
- the dashboard's port is free.

Each finding is one line: ``ok``, ``warn``, or ``MISSING`` / ``FAIL`` (which make the exit status 1).
"""
from __future__ import annotations

import socket
import threading
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from common import buttons
from common.config import ConfigError
from sbd import registry
from sbd.graph import ServiceSpec

OK, WARN, MISSING, FAIL = "ok", "warn", "MISSING", "FAIL"
OPEN_TIMEOUT_S = 10.0   # longest a driver may take to open its device (a Create's first frame, a box's HELLO)
FRAME_TIMEOUT_S = 5.0   # longest a camera may take to deliver its first frame


@dataclass
class Finding:
    service: str   # the compose service it is about
    level: str     # OK, WARN, MISSING or FAIL
    text: str

    def line(self) -> str:
        return f"  {self.level:<8} {self.service}: {self.text}"


@dataclass
class Built:
    """One service of the profile as ``sbd run`` would make it: its spec, class and options."""

    spec: ServiceSpec
    service: str              # "device", "tracker", ...
    cls: type
    options: Any


def _within(seconds: float, fn: Callable[[], Any]) -> Any:
    """``fn()`` on a thread of its own, given ``seconds``; ``TimeoutError`` if it is not done by then (a driver
    stuck on a device that never answers must not hang the check; the daemon thread is left behind)."""
    out: dict[str, Any] = {}

    def run() -> None:
        try:
            out["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            out["error"] = exc

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(seconds)
    if worker.is_alive():
        raise TimeoutError(f"no answer within {seconds:g} s")
    if "error" in out:
        raise out["error"]
    return out.get("value")


# -- the parts ----------------------------------------------------------------------------------------------
def build(specs: Iterable[ServiceSpec], findings: list[Finding]) -> list[Built]:
    """The services' classes and options; a command that does not parse is a FAIL."""
    built = []
    for spec in specs:
        if spec.is_router or spec.argv[:1] != ["run"] or len(spec.argv) < 2:
            continue
        try:
            cls, options = registry.options_for(spec.argv[1], spec.argv[2:])
        except (ConfigError, registry.UnknownName) as exc:
            findings.append(Finding(spec.name, FAIL, f"sbd {' '.join(spec.argv)}: {exc}"))
            continue
        except SystemExit:  # argparse has printed why
            findings.append(Finding(spec.name, FAIL, f"sbd {' '.join(spec.argv)}: not a valid command"))
            continue
        built.append(Built(spec, spec.argv[1], cls, options))
    return built


def check_paths(specs: Iterable[ServiceSpec], findings: list[Finding]) -> set[str]:
    """Every host path of a service's ``devices`` exists; returns the services whose paths all do."""
    import os

    from sbd.compose import device_pair

    ready = set()
    for spec in specs:
        missing = [(h, c) for h, c in map(device_pair, spec.devices) if not os.path.exists(h)]
        for host, container in missing:
            findings.append(Finding(spec.name, MISSING, f"{host} not found: plug the device in, or say where it is "
                                                       f"with sbd up --device PATH:{container}"))
        if not missing:
            ready.add(spec.name)
    return ready


def check_device(b: Built, findings: list[Finding]) -> None:
    """Open the device with the service's own driver (what ``sbd run device`` does first), then close it."""
    from services.devices.base import DeviceService

    if not (isinstance(b.cls, type) and issubclass(b.cls, DeviceService) and b.cls.supervised):
        return
    try:
        service = b.cls(b.options)
        driver = _within(OPEN_TIMEOUT_S, service.open_driver)
    except Exception as exc:  # noqa: BLE001 - any failure to open is the finding
        findings.append(Finding(b.spec.name, FAIL, f"{b.options.driver} on {b.options.port}: {exc}"))
        return
    try:
        names = list(driver.button_names) if hasattr(driver, "button_names") else None
        findings.append(Finding(b.spec.name, OK, f"{service.describe()} opens and answers"))
        if names is not None:
            needed = [n for n in (buttons.TRAINING, buttons.RESET, buttons.APPROVE, buttons.DISAPPROVE)
                      if n not in names]
            actions = [n for n in buttons.ACTIONS if n not in names]
            if needed:
                findings.append(Finding(b.spec.name, MISSING, f"the box has no button {', '.join(needed)} "
                                                              f"(it has {', '.join(names) or 'none'})"))
            if actions:
                findings.append(Finding(b.spec.name, WARN, f"no action button {', '.join(actions)}: "
                                                           "that action cannot be taught"))
    finally:
        service.close_driver(driver, lost=False)


def calibrated(b: Built, findings: list[Finding]) -> bool:
    """A camera tracker's floor calibration file exists (whether or not the camera is plugged in)."""
    import os

    path = getattr(b.options, "calibration", None) if b.service == "tracker" else None
    if not path or os.path.exists(path):
        return True
    findings.append(Finding(b.spec.name, MISSING, f"floor calibration {path} not found: lay the reference markers "
                            "on the floor and make it with sbd calibrate camera --image FRAME --reference "
                            f"ID:X,Y ... --out {path} (docs/TRACKERS.md)"))
    return False


def check_camera(b: Built, findings: list[Finding]) -> None:
    """The camera opens and gives a frame of the calibration's size; an ArUco tracker's markers in view."""
    from services.tracker.aruco_detect import detect
    from services.tracker.camera_tracker import CameraTracker

    if not (isinstance(b.cls, type) and issubclass(b.cls, CameraTracker)):
        return
    o = b.options
    if not calibrated(b, findings):
        return
    try:
        tracker = b.cls(o)  # opens the camera and loads the calibration, as the service does
    except ConfigError as exc:
        findings.append(Finding(b.spec.name, FAIL, str(exc)))
        return
    tracker.grabber.start()
    try:
        frame = tracker.grabber.take(timeout=FRAME_TIMEOUT_S)
    finally:
        tracker.grabber.stop()
    if frame is None:
        findings.append(Finding(b.spec.name, FAIL, f"camera {o.camera} opens but gave no frame in "
                                                   f"{FRAME_TIMEOUT_S:g} s"))
        return
    h, w = frame.image.shape[:2]
    cal = tracker.calibration
    text = f"camera {o.camera} gives {w}x{h} frames"
    if cal is not None and cal.image_size and tuple(cal.image_size) != (w, h):
        findings.append(Finding(b.spec.name, FAIL, f"{text}, but {o.calibration} was made for "
                                                   f"{cal.image_size[0]}x{cal.image_size[1]}: calibrate again"))
        return
    findings.append(Finding(b.spec.name, OK, text + (f", calibrated ({cal.kind}, {o.calibration})" if cal else "")))
    if not hasattr(tracker, "specs"):
        return
    found = detect(tracker.detector, frame.image)
    for spec in tracker.specs:
        ids = "+".join(map(str, spec.ids))
        seen = [i for i in spec.ids if i in found]
        if seen:
            findings.append(Finding(b.spec.name, OK, f"{spec.entity}: marker {ids} in view"))
        else:
            findings.append(Finding(b.spec.name, WARN, f"{spec.entity}: marker {ids} not in view now"))


def published_poses(b: Built) -> set[str] | None:
    """The entities whose ``pose/`` this service publishes (None: any, a replay)."""
    o = b.options
    if b.service == "tracker":
        source = o.source
        if source == "replay":
            return None
        if hasattr(o, "marker_items"):
            from services.tracker.aruco_detect import dictionary_size, parse_markers
            return {s.entity for s in parse_markers(o.marker_items(), dictionary_size(o.dictionary))}
        if source in ("sim-walker", "sim-demonstrator") and getattr(o, "features", "planar") == "planar":
            return {o.entity}
    if b.service == "device" and o.driver == "sim-create":
        return {o.robot}
    return set()


def needed_poses(b: Built) -> list[tuple[str, str]]:
    """(entity, why) of every ``pose/`` this service steers or learns by."""
    o = b.options
    if b.service == "kinematics" and o.model == "create":
        return [(o.robot, "its robot's pose"), *([(o.leader, "the leader's pose")] if o.leader else [])]
    if b.service == "matcher" and o.features == "planar":
        out = [(o.leader, "the leader's pose"), (o.robot, "its robot's pose in play")]
        if o.teacher and o.teacher != o.robot:
            out.append((o.teacher, "the teacher's pose in record"))
        return out
    return []


def body_of(b: Built) -> str | None:
    """The body description a device or a kinematics of a wheeled robot reads."""
    o = b.options
    if b.service == "device":
        return {"create": getattr(o, "profile", None), "sim-create": getattr(o, "body", None)}.get(o.driver)
    if b.service == "kinematics":
        from services.kinematics.service import MODEL_KINDS
        return o.body or o.profile or MODEL_KINDS[o.model][1]
    return None


def check_graph(built: list[Built], findings: list[Finding]) -> None:
    """Poses with a publisher, robots with a device, one body per robot, boxes that exist."""
    sources: dict[str, str] = {}
    anything = None
    for b in built:
        poses = published_poses(b)
        if poses is None:
            anything = b.spec.name
            continue
        for entity in poses:
            sources.setdefault(entity, b.spec.name)
    for b in built:
        for entity, why in needed_poses(b):
            if entity in sources:
                continue
            if anything:
                findings.append(Finding(b.spec.name, WARN, f"pose/{entity} ({why}) only if {anything} replays it"))
            else:
                findings.append(Finding(b.spec.name, MISSING, f"nobody publishes pose/{entity} ({why}): add a "
                                "tracker for it (an ArUco marker: --markers ID:" + entity + ")"))
    devices = {b.options.robot: b for b in built if b.service == "device"}
    for b in built:
        if b.service not in ("kinematics", "matcher"):
            continue
        robot = b.options.robot
        if robot not in devices:
            findings.append(Finding(b.spec.name, MISSING, f"no device for {robot} in the profile"))
            continue
        if b.service == "kinematics":
            mine, theirs = body_of(b), body_of(devices[robot])
            if theirs is not None and mine != theirs:
                findings.append(Finding(b.spec.name, FAIL, f"body {mine}, but {devices[robot].spec.name} drives "
                                        f"{robot} as {theirs}: give both the same body (--body / --profile)"))
            elif theirs is not None:
                findings.append(Finding(b.spec.name, OK, f"{robot}'s device and kinematics read one body, {mine}"))
    for b in built:
        if b.service == "ui-buttons" and not b.options.keyboard and b.options.device not in devices:
            findings.append(Finding(b.spec.name, WARN, f"no button box {b.options.device!r} in the profile: only "
                                                       "the dashboard's buttons teach"))


def check_ports(built: list[Built], findings: list[Finding]) -> None:
    """A dashboard's HTTP port is free."""
    for b in built:
        http = getattr(b.options, "http", None) if b.service == "dashboard" else None
        if not http:
            continue
        host, _, port = http.rpartition(":")
        if port == "0":
            continue
        with socket.socket() as s:
            try:
                s.bind((host.strip("[]") or "0.0.0.0", int(port)))
            except OSError as exc:
                findings.append(Finding(b.spec.name, FAIL, f"cannot serve on {http}: {exc.strerror} "
                                                           f"(sbd up --http HOST:PORT takes another)"))
                continue
        findings.append(Finding(b.spec.name, OK, f"{http} is free"))


def run(specs: list[ServiceSpec]) -> list[Finding]:
    """Every finding about the local ``specs`` (``sbd.compose.on_host`` already applied)."""
    findings: list[Finding] = []
    ready = check_paths(specs, findings)
    built = build(specs, findings)
    for b in built:
        if b.spec.name in ready:
            check_device(b, findings)
            check_camera(b, findings)
        else:
            calibrated(b, findings)
    check_graph(built, findings)
    check_ports(built, findings)
    return findings


def report(findings: list[Finding], out: Any) -> int:
    """Print the findings, worst kinds counted at the end; 1 if anything is missing or failed."""
    for f in findings:
        print(f.line(), file=out)
    bad = [f for f in findings if f.level in (MISSING, FAIL)]
    missing = sum(f.level == MISSING for f in findings)
    print(f"sbd up --check: {missing} missing, {len(bad) - missing} failed, "
          f"{sum(f.level == WARN for f in findings)} warnings", file=out)
    return 1 if bad else 0
