"""``sbd run dashboard [--http 127.0.0.1:8080] [--arena 6]``: the session's live web page.

Follows ``pose/*``, ``joints/*``, ``mode`` and the liveliness tokens ``alive/**``; polls ``srv/matcher/*/status``
(``--poll`` Hz) and ``srv/matcher/<robot>/datasets`` (every 2 s, and at once when a matcher's datasets change) on its
own thread; serves the page and its SSE stream (``server``) and sends it a ``live`` frame ``--fps`` times a
second and a ``status`` event after every poll and on every liveliness change.

Arms and humanoids are drawn in 3-D from their body (``bodies.load_body``) and ``joints/<robot>``, with the
effector target (``target/<robot>`` kind ``effector``) and the faces ``touch/<robot>`` says are pressed; which body a
robot has comes from its device's status (``body``, polled from ``srv/device/*/status``) or ``--body ROBOT=NAME``.
A face of the drawing held down with the mouse is a touch: ``touch/<robot>`` pressed, then released.

Motion programs: ``program/<robot>`` (latched) and ``state/<robot>.effector`` while that robot records are kept
for the page's programs panel, which reaches the robot's motions service through ``POST /api/motions``
(``srv/motions/<robot>/<op>``, ``MOTIONS_OPS``).

The page's controls go to the bus as a real box's would: the teaching buttons are presses of the virtual box
``device/<--device>/button`` (ui-buttons decides chords, holds and modes exactly as for the Arduino box; undo is
the approve+disapprove chord), and a dragged marker is published as ``pose/<entity>`` by the service's loop at a
steady ``--drag-rate`` (40 Hz) while the drag lasts, whatever rate the page manages to send at. Buttons a page
holds are released when its stream ends (closed tab, lost network) and when the dashboard stops.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from bodies import ArticulatedBody, load_body
from common.bus import Publisher
from common.buttons import BUTTONS, UNDO_CHORD
from common.config import CommonOptions, ConfigError, option
from common.keys import check_id
from common.service import Service
from services.dashboard.robots import Box, RobotModes, boxes_from_status
from services.dashboard.server import DashboardServer
from services.dashboard.state import DashboardConfig, DashboardState, body_view

DATASETS_EVERY_S = 2.0  # the datasets list is refreshed at least this often (our choice)
DRAG_TIMEOUT_S = 0.5    # a drag the page stopped updating (closed, frozen) ends after this long (our choice; the
                        # page sends at least every 0.2 s while the mouse is held still)
MODE_SILENT_S = 2.5     # no mode message for this long: the page says nobody owns it (≥1 Hz: docs/WIRE.md §7)
# what the programs panel may ask a motions service (docs/MOTIONS.md); the rest (put, import, library) is not
# something a page's buttons do
MOTIONS_OPS = ("list", "get", "edit", "undo", "redo", "select", "play", "stop", "record", "delete", "restore",
               "trash")
MOTIONS_TIMEOUT_S = 5.0  # a motions op answers in milliseconds; a big `get` (20 000 points) in well under this


def parse_http(value: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8080`` for IPv6; port 0: any free port) → (host, port); ConfigError otherwise."""
    host, sep, port_text = value.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not sep or not host or not 0 <= port <= 65535:
        raise ConfigError(f"option 'http': expected HOST:PORT such as 127.0.0.1:8080, got {value!r}")
    return host, port


@dataclass
class DashboardOptions(CommonOptions):
    http: str = option("127.0.0.1:8080", "HOST:PORT to serve the page on (port 0: any free port)",
                       metavar="HOST:PORT")
    token: str | None = option(None, "token every request must show (default: none on loopback, else one "
                               "generated and logged once; docs/SECURITY.md §5)")
    arena: float = option(6.0, "side of the square arena centred on the origin, m", gt=0)
    device: str = option("box", "the button box the on-screen buttons press (device/<device>/button)", id=True)
    puppets: list[str] = option(["person", "robot1"],
                                "entities the page offers to drag before any pose of theirs is heard", id=True)
    fps: float = option(25.0, "Hz of the live frames sent to the page", gt=0)
    drag_rate: float = option(40.0, "Hz of the poses of a dragged marker (seed 000's motion capture ran at 40 Hz)",
                              gt=0)
    poll: float = option(2.0, "Hz of the matcher and device status polls", gt=0)
    body: list[str] = option([], "ROBOT=NAME: the body (a shipped name or a .toml path) of a robot whose device "
                                 "status names none; repeatable", repeat=True, metavar="ROBOT=NAME")

    def validate(self) -> None:
        super().validate()
        parse_http(self.http)
        for robot, name in parse_bodies(self.body).items():
            load_articulated(name, f"option 'body' ({robot}={name})")


def parse_bodies(values: list[str]) -> dict[str, str]:
    """``["arm1=so101", ...]`` → ``{"arm1": "so101"}``; ConfigError naming the bad entry."""
    out = {}
    for value in values:
        robot, sep, name = value.partition("=")
        if not sep or not name:
            raise ConfigError(f"option 'body': expected ROBOT=NAME such as arm1=so101, got {value!r}")
        try:
            out[check_id(robot, "robot")] = name
        except ValueError as exc:
            raise ConfigError(f"option 'body': {exc}") from None
    return out


def load_articulated(name: str, where: str) -> ArticulatedBody:
    """The arm or humanoid body ``name``; ConfigError (``where`` first) for another kind or a bad file."""
    body = load_body(name)
    if not isinstance(body, ArticulatedBody):
        raise ConfigError(f"{where}: {name!r} is a {body.kind} body; the 3-D view draws arms and humanoids")
    return body


class DashboardService(Service):
    """The live web page of a session; see the module docstring."""

    name = "dashboard"
    Options = DashboardOptions

    def __init__(self, options: DashboardOptions) -> None:
        self.rate_hz = options.drag_rate  # the loop publishes drags; live frames go out every few ticks
        super().__init__(options)
        self.state = DashboardState(DashboardConfig(arena_m=options.arena))
        self.server: DashboardServer | None = None
        self.buttons = BUTTONS
        self.chord = UNDO_CHORD
        self._pose_pubs: dict[str, Publisher] = {}
        self._drags: dict[str, tuple[dict, float]] = {}  # entity -> (pose to publish, monotonic time of its update)
        self._next_frame = 0.0
        self._held: dict[str, set[tuple[str, str]]] = {}  # page (client id, "" for none) -> (box, button) held
        self.robot_modes = RobotModes()  # each robot's mode (docs/WIRE.md §10.1)
        self.boxes: list[Box] = []       # the teaching boxes ui-buttons serves, polled
        self._box_pubs: dict[str, Publisher] = {}
        self._lock = threading.RLock()  # held buttons, drags and publishers: HTTP threads and the loop
        self._quit = threading.Event()
        self._poll_now = threading.Event()  # a liveliness change: poll and send the status at once
        self._poller: threading.Thread | None = None
        self._ds_signature: dict[str, tuple] = {}
        self._option_bodies = parse_bodies(options.body)
        self._bodies: dict[str, dict | str] = {}  # body name -> body_view, or the error loading it gave
        self._touching: dict[str, set[tuple[str, str]]] = {}  # page -> (robot, sensor) it holds pressed
        self._touch_pubs: dict[str, Publisher] = {}
        self.counts = {"poses": 0, "presses": 0, "released": 0, "polls": 0, "poll_errors": 0, "refused": 0,
                       "touches": 0}

    def setup(self) -> None:
        assert self.bus is not None
        self.button_pub = self._box_pub(self.options.device)
        self.bus.subscribe("pose", lambda key, msg: self.state.on_pose(key.rsplit("/", 1)[1], msg, time.time()),
                           "*")
        self.bus.subscribe("joints",
                           lambda key, msg: self.state.on_joints(key.rsplit("/", 1)[1], msg, time.time()), "*")
        self.bus.subscribe("target",
                           lambda key, msg: self.state.on_target(key.rsplit("/", 1)[1], msg, time.time()), "*")
        self.bus.subscribe("touch",
                           lambda key, msg: self.state.on_touch(key.rsplit("/", 1)[1], msg, time.time()), "*")
        self.bus.subscribe("program",
                           lambda key, msg: self.state.on_program(key.rsplit("/", 1)[1], msg, time.time()), "*")
        self.bus.subscribe("state",
                           lambda key, msg: self.state.on_state(key.rsplit("/", 1)[1], msg, time.time()), "*")
        self.bus.subscribe("action",  # discrete actions sent to the robots: the page flashes them (actions.js)
                           lambda key, msg: self.state.on_action(key.rsplit("/", 1)[1], msg, time.time()), "*")
        self.mode_heard = self.bus.latest("mode")
        # every robot's mode: the session-wide key and each robot's own (docs/WIRE.md §10.1)
        self.bus.subscribe("mode", lambda key, msg: self.robot_modes.on_session(msg["mode"], time.monotonic()))
        self.bus.subscribe("mode", lambda key, msg: self.robot_modes.on_robot(key.rsplit("/", 1)[1], msg["mode"],
                                                                               time.monotonic()), "*")
        self.bus.watch_alive(self._on_alive)
        host, port = parse_http(self.options.http)
        try:
            tls = self.bus.config.tls  # --tls: HTTPS with the dashboard's certificate (docs/SECURITY.md §5)
            self.server = DashboardServer(host, port, self, token=self.options.token,
                                          tls=(tls.cert, tls.key) if tls else None)
        except OSError as exc:
            raise ConfigError(f"option 'http': cannot serve on {self.options.http}: {exc.strerror or exc}") from None
        self.server.start()
        self._poller = threading.Thread(target=self._poll_loop, name="dashboard-poll", daemon=True)
        self._poller.start()
        self.log.info("dashboard at %s", self.server.url)
        print(f"dashboard at {self.server.url}", flush=True)

    def tick(self, now: float) -> None:
        self._publish_drags(now)
        mono = time.monotonic()
        if mono >= self._next_frame:
            self._next_frame = max(self._next_frame + 1.0 / self.options.fps, mono)
            if self.server is not None and self.server.client_count():
                self.server.broadcast("live", self.state.live(now, self.mode))

    def _publish_drags(self, now: float) -> None:
        """Every marker being dragged, at the loop's rate; a drag not updated for DRAG_TIMEOUT_S ends."""
        robots = self.state.robots() if self.mode == "play" else []
        with self._lock:  # held throughout, so that a drag's last pose (from its `end`) is never followed by one
            for entity, (msg, updated) in list(self._drags.items()):
                if time.monotonic() - updated > DRAG_TIMEOUT_S or entity in robots:
                    self._end_drag(entity)
                else:
                    self._put_pose(entity, {**msg, "t": now})

    def teardown(self) -> None:
        self._quit.set()
        self._poll_now.set()
        if self.server is not None:
            self.server.close()  # ends every stream: their held buttons are released on the way
        with self._lock:
            clients = set(self._held) | set(self._touching)
        for client in clients:
            self.release(client)
        if self._poller is not None:
            self._poller.join(2.0)

    def status(self) -> dict:
        server = self.server
        with self._lock:
            dragging = sorted(self._drags)
        return {"http": server.url if server else None, "clients": server.client_count() if server else 0,
                "device": self.options.device, "dragging": dragging, "sse_served": server.served if server else 0,
                "sse_dropped": server.dropped if server else 0, **self.counts}

    # -- the bus side --------------------------------------------------------------------------------------
    def _on_alive(self, service: str, instance: str, present: bool) -> None:
        self.state.on_alive(service, instance, present, time.time())
        self._poll_now.set()

    def _poll_loop(self) -> None:
        """Poll the matchers and send the status, ``--poll`` times a second, until the service stops."""
        period = 1.0 / self.options.poll
        datasets_due = 0.0
        while not self._quit.is_set():
            started = time.monotonic()
            self._poll_now.clear()
            try:
                changed = self._poll_matchers(timeout=min(period * 0.8, 1.0))
                self._poll_devices(timeout=min(period * 0.8, 1.0))
                self._poll_boxes(timeout=min(period * 0.8, 1.0))
                if changed or started >= datasets_due:
                    self._poll_datasets(timeout=min(period * 0.8, 1.0))
                    datasets_due = started + DATASETS_EVERY_S
            except Exception as exc:  # a poll must never end the loop (the bus may be between routers)
                self.counts["poll_errors"] += 1
                self.bus.error("matcher poll", exc)
            if self.server is not None and not self._quit.is_set():
                self.server.broadcast("status", self._status_event())
            self._poll_now.wait(max(0.0, period - (time.monotonic() - started)))

    def _poll_matchers(self, timeout: float) -> bool:
        """Ask every matcher for its status; True when one's datasets changed (ask for them at once)."""
        self.counts["polls"] += 1
        changed = False
        selector = f"{self.bus.keys.prefix}/srv/matcher/*/status"
        for key, reply in self.bus.query(selector, timeout=timeout):
            if not key or "error" in reply:
                continue
            # A queryable replies on the query's key expression (the wildcard), so the id comes from the reply.
            instance = key.split("/")[-2]
            instance = str(reply.get("id") or "") if instance == "*" else instance
            if not instance:
                continue
            self.state.on_matcher_status(instance, reply, time.time())
            robot = str(reply.get("robot") or instance)
            signature = (reply.get("datasets"), reply.get("frames"), str(reply.get("recording")))
            if self._ds_signature.get(robot) != signature:
                self._ds_signature[robot] = signature
                changed = True
        return changed

    def _poll_devices(self, timeout: float) -> None:
        """The body each device says its robot has (a ``body`` field in its status)."""
        for key, reply in self.bus.query(f"{self.bus.keys.prefix}/srv/device/*/status", timeout=timeout):
            body = reply.get("body") if key and "error" not in reply else None
            if isinstance(body, str) and body:
                instance = key.split("/")[-2]
                robot = str(reply.get("robot") or (reply.get("id") if instance == "*" else instance) or "")
                if robot:
                    self.state.on_device_body(robot, body)

    def _poll_boxes(self, timeout: float) -> None:
        """The teaching boxes and the robot each teaches alone (ui-buttons ``--robot``), for the robot selector."""
        self.boxes = boxes_from_status(self.bus.query(f"{self.bus.keys.prefix}/srv/ui-buttons/*/status",
                                                      timeout=timeout))

    def robots_view(self) -> dict:
        """The selector's data: each robot's mode, and the boxes (device, robot or None for every robot)."""
        boxes = list(self.boxes)
        named = [*self.state.robots(), *(b.robot for b in boxes if b.robot)]
        return {"robot_modes": self.robot_modes.modes(named),
                "boxes": [{"device": b.device, "robot": b.robot} for b in boxes]}

    def bodies(self) -> dict[str, str]:
        """Robot → body name: what its device says, else ``--body``."""
        return {**self._option_bodies, **self.state.device_bodies()}

    def _poll_datasets(self, timeout: float) -> None:
        """The datasets of every robot a matcher answered for (its active matcher answers under the robot)."""
        for robot in self.state.robots():
            replies = self.bus.query(self.bus.keys.srv("matcher", robot, "datasets"), timeout=timeout)
            for key, reply in replies[:1]:
                if key and "error" not in reply:
                    self.state.on_datasets(robot, reply, time.time())

    def _mode_age(self) -> float | None:
        if self.mode_heard.msg is None:
            return None
        return round(time.monotonic() - self.mode_heard.received, 3)

    def _status_event(self) -> dict:
        status = self.state.status(time.time())
        age = self._mode_age()
        status.update({"mode": self.mode, "mode_age": age, "mode_owned": age is not None and age <= MODE_SILENT_S,
                       "clients": self.server.client_count() if self.server else 0, "bodies": self.bodies(),
                       **self.robots_view()})
        return status

    # -- the page's side (Handlers of the server; called on HTTP threads) ----------------------------------
    def snapshot(self) -> dict:
        snap = self.state.snapshot(time.time(), self.mode)
        snap["status"].update(self._status_event())
        c = self.state.config
        snap["config"] = {"session": self.options.session, "arena_m": c.arena_m, "trail_s": c.trail_s,
                          "joints_s": c.joints_s, "stale_s": c.stale_s, "device": self.options.device,
                          "puppets": list(self.options.puppets), "buttons": list(self.buttons),
                          "http": self.server.url if self.server else None}
        return snap

    def body(self, robot: str) -> dict:
        """The drawing of ``robot``'s body (``body_view``); LookupError when it has none or it cannot be read."""
        name = self.bodies().get(robot)
        if name is None:
            raise LookupError(f"robot {robot!r} has no known body (its device's status names none and no "
                              f"--body {robot}=NAME was given)")
        with self._lock:
            view = self._bodies.get(name)
        if view is None:
            try:
                view = body_view(load_articulated(name, f"body of {robot!r}"))
            except ConfigError as exc:
                view = str(exc)
            with self._lock:
                self._bodies[name] = view
        if isinstance(view, str):
            raise LookupError(view)
        return {"robot": robot, **view}

    def touch(self, client: str | None, robot: str, sensor: str, pressed: bool) -> dict:
        """A face of the drawn robot pressed (True) or let go (False): ``touch/<robot>`` ``{t, sensor, pressed}``,
        as a real touch pad's edges."""
        if self._quit.is_set():
            raise ValueError("the dashboard is stopping")
        check_id(robot, "robot")
        try:
            faces = self.body(robot)
        except LookupError as exc:
            raise ValueError(f"field 'robot': {exc}") from None
        link, _, face = sensor.partition("/")
        if face not in faces["faces"] or not any(k["name"] == link and k["size"] for k in faces["links"]):
            raise ValueError(f"field 'sensor': {sensor!r} is not a face of {robot}'s body {faces['name']!r} "
                             f"(<link>/<face>, faces {', '.join(faces['faces'])})")
        owner = client or ""
        with self._lock:
            held = self._touching.setdefault(owner, set())
            (held.add if pressed else held.discard)((robot, sensor))
            if not held:
                self._touching.pop(owner, None)
            self._put_touch(robot, sensor, pressed)
        return {"ok": True, "published": {"robot": robot, "sensor": sensor, "pressed": pressed}}

    def _put_touch(self, robot: str, sensor: str, pressed: bool) -> None:
        with self._lock:
            pub = self._touch_pubs.get(robot)
            if pub is None:
                pub = self._touch_pubs[robot] = self.publisher("touch", robot)
            pub.put({"t": time.time(), "sensor": sensor, "pressed": pressed})
            self.counts["touches"] += 1

    def motions(self, client: str | None, robot: str, op: str, request: dict) -> dict:
        """The programs panel: one operation of the motions service of ``robot`` (``srv/motions/<robot>/<op>``),
        its reply as it is; its error reply is a ValueError (a 400 naming what the service refused)."""
        if self._quit.is_set():
            raise ValueError("the dashboard is stopping")
        check_id(robot, "robot")
        if op not in MOTIONS_OPS:
            raise ValueError(f"field 'op': {op!r} is not a programs panel operation ({', '.join(MOTIONS_OPS)})")
        try:
            return self.bus.call(self.bus.keys.srv("motions", robot, op), request, timeout=MOTIONS_TIMEOUT_S)
        except RuntimeError as exc:
            raise ValueError(str(exc)) from None

    def _box_pub(self, device: str) -> Publisher:
        with self._lock:
            pub = self._box_pubs.get(device)
            if pub is None:
                pub = self._box_pubs[device] = self.publisher("device/button", device)
            return pub

    def press(self, client: str | None, button: str, pressed: bool | None, device: str | None = None) -> dict:
        """A press of the virtual box: ``pressed`` True/False mirrors the page's button going down/up, None is
        a tap (down then up); ``undo`` is the approve+disapprove chord (a tap). ``device``: the box pressed
        (default ``--device``): one of the boxes ui-buttons serves, e.g. the box that teaches one robot alone."""
        if self._quit.is_set():
            raise ValueError("the dashboard is stopping")
        device = device or self.options.device
        if device != self.options.device and device not in {b.device for b in self.boxes}:
            raise ValueError(f"field 'device': no ui-buttons serves the box {device!r}; boxes: "
                             f"{', '.join(sorted({self.options.device, *(b.device for b in self.boxes)}))}")
        if button == "undo":
            if pressed is False:
                return {"ok": True, "published": []}
            a, d = self.chord
            changes = [(a, True), (d, True), (a, False), (d, False)]
        elif button in self.buttons:
            changes = [(button, True), (button, False)] if pressed is None else [(button, pressed)]
        else:
            raise ValueError(f"field 'button': unknown button {button!r}; known: {', '.join(self.buttons)}, undo")
        owner = client or ""
        with self._lock:
            held = self._held.setdefault(owner, set())
            pub = self._box_pub(device)
            for name, down in changes:
                (held.add if down else held.discard)((device, name))
                pub.put({"t": time.time(), "button": name, "pressed": down})
                self.counts["presses"] += 1
            if not held:
                self._held.pop(owner, None)
        return {"ok": True, "published": [{"button": n, "pressed": p} for n, p in changes]}

    def release(self, client: str) -> dict:
        """Let go of every button the page ``client`` holds (it went away)."""
        with self._lock:
            held_on = sorted(self._held.pop(client, set()))
            for device, name in held_on:
                self._box_pub(device).put({"t": time.time(), "button": name, "pressed": False})
                self.counts["released"] += 1
            held = [name if device == self.options.device else f"{device}:{name}" for device, name in held_on]
            touching = sorted(self._touching.pop(client, set()))
            for robot, sensor in touching:
                self._put_touch(robot, sensor, False)
                self.counts["released"] += 1
        let_go = held + [f"{robot}:{sensor}" for robot, sensor in touching]
        if let_go:
            self.log.info("page %s went away holding %s: released", client or "(anonymous)", ", ".join(let_go))
        return {"ok": True, "released": let_go}

    def client_gone(self, client: str) -> None:
        self.release(client)  # the bus is still open: teardown closes the server first

    def pose(self, client: str | None, entity: str, x: float, y: float, theta: float | None, end: bool) -> dict:
        """A dragged marker at ``(x, y)``: published at once, then by the loop at ``--drag-rate`` until the drag
        ends (``end``, or no update for DRAG_TIMEOUT_S). Heading from the drag direction unless ``theta``."""
        if self._quit.is_set():
            raise ValueError("the dashboard is stopping")
        check_id(entity, "entity")
        if self.mode == "play" and entity in self.state.robots():
            self.counts["refused"] += 1
            raise ValueError(f"field 'entity': {entity!r} is driven by its matcher in play; drag its leader")
        now = time.time()
        msg = self.state.drag(entity, x, y, now, theta)
        with self._lock:
            new = entity not in self._drags
            if not end:
                self._drags[entity] = (msg, time.monotonic())
            if new or end:  # a drag's first and last poses go out at once; the loop keeps the rate in between
                self._put_pose(entity, msg)
            if end:
                self._end_drag(entity)
        return {"ok": True, "pose": msg}

    def _put_pose(self, entity: str, msg: dict) -> None:
        with self._lock:
            pub = self._pose_pubs.get(entity)
            if pub is None:
                pub = self._pose_pubs[entity] = self.publisher("pose", entity)
            pub.put(msg)
            self.counts["poses"] += 1

    def _end_drag(self, entity: str) -> None:
        with self._lock:
            self._drags.pop(entity, None)
        self.state.end_drag(entity)
