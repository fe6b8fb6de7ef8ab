"""The service graph, once: which ``sbd`` processes a robot and its person need, with which arguments.

``sbd demo`` and the system benches start their processes from these specs; ``compose.yaml`` (which
``docker compose`` and ``sbd up`` read) is checked against ``profile("sim")`` and ``profile("hardware")`` by a
test, so the hand-written file and this one cannot drift apart. A spec's ``argv`` is the container's command
after ``sbd``, without endpoints: the harness (``sbd.procs``) adds client mode, the router and the session.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

ROBOT = "robot1"                     # the robot of one pair (compose.yaml, the demo)
PERSON = "person"                    # the entity a planar robot reacts to
TEACHER = "broom"                    # the broomstick robot a teacher moves while recording
ROUTER_LISTEN = "tcp/0.0.0.0:7447"   # the router's endpoint in a container (Zenoh's default port)
BOX = "box"                          # the teaching box's device id
# the hardware profile's devices, as a container sees them (compose.yaml maps the host's onto them)
CREATE_PORT = "/dev/ttyUSB0"         # the Create 2's USB serial cable (an FTDI adapter)
BOX_PORT = "/dev/ttyACM0"            # the teaching box's Arduino Uno
CAMERA = "/dev/video0"               # the webcam looking down at the floor (docs/TRACKERS.md)
CALIBRATION = "data/floor.json"      # its floor calibration (sbd calibrate camera --out data/floor.json)
BODY = "create2"                     # the hardware robot's body: its device and its kinematics read it
# who wears which ArUco marker (docs/TRACKERS.md): the person's shoes, the robot, the teacher's broomstick robot
MARKERS = f"7+8:{PERSON},12:{ROBOT},20:{TEACHER}"
DASHBOARD_HTTP = "0.0.0.0:8080"      # the dashboard in a container; compose publishes it on the host's loopback
DASHBOARD_PORTS = ["127.0.0.1:8080:8080"]
RESTART_POLICIES = ("no", "always", "on-failure", "unless-stopped")


@dataclass
class ServiceSpec:
    """One process of the graph."""

    name: str                            # the process's name: the log prefix, the compose service
    argv: list[str]                      # the command after "sbd", e.g. ["run", "matcher", "--robot", "robot1"]
    profiles: list[str] = field(default_factory=list)  # compose profiles it runs in (none: every profile)
    restart: str = "no"                  # Compose restart policy: no | always | on-failure | unless-stopped
    alive: tuple[str, str] | None = None  # the liveliness token (service, id) that says it is up
    devices: list[str] = field(default_factory=list)  # Compose devices, HOST:CONTAINER paths the command opens
    ports: list[str] = field(default_factory=list)    # Compose ports, [IP:]HOST:CONTAINER it serves on
    packed: list[tuple[str, str]] = field(default_factory=list)  # a pack's other services' tokens (``pack``)

    @property
    def is_router(self) -> bool:
        return bool(self.argv) and self.argv[0] == "router"

    @property
    def tokens(self) -> set[tuple[str, str]]:
        """Every liveliness token that says this process is up (a pack has one per service)."""
        return ({self.alive} if self.alive is not None else set()) | set(self.packed)


def _opt(name: str, value: object | None) -> list[str]:
    return [] if value is None else [f"--{name}", str(value)]


# -- one spec per kind of process ---------------------------------------------------------------------------
def router(name: str = "router", listen: str = ROUTER_LISTEN) -> ServiceSpec:
    return ServiceSpec(name, ["router", "--listen", listen])


def walker(person: str = PERSON, seed: int = 1, name: str = "walker") -> ServiceSpec:
    """A simulated person walking the arena (``--seed`` picks the path)."""
    return ServiceSpec(name, ["run", "tracker", "--source", "sim-walker", "--entity", person, "--seed", str(seed)],
                       alive=("tracker", person))


def puppet(entity: str, seed: int, name: str = "leader") -> ServiceSpec:
    """The dancing puppet (seed 001): a joint-space leader."""
    return ServiceSpec(name, ["run", "tracker", "--source", "sim-puppet", "--entity", entity, "--seed", str(seed)],
                       alive=("tracker", entity))


def demonstrator(style: str, seed: int, teacher: str = TEACHER, leader: str = PERSON, features: str | None = None,
                 name: str = "teacher", robot: str | None = None) -> ServiceSpec:
    """The scripted teacher acting out ``style`` around ``leader``; with ``robot`` it teaches that robot alone
    (its action presses on ``ui/event/<robot>``) and puppets it in ``imitate``."""
    return ServiceSpec(name, ["run", "tracker", "--source", "sim-demonstrator", *_opt("features", features),
                              "--style", style, "--entity", teacher, "--leader", leader, "--seed", str(seed),
                              *_opt("robot", robot)],
                       alive=("tracker", teacher))


def device(driver: str, robot: str = ROBOT, *extra: str, name: str = "robot") -> ServiceSpec:
    """A device service (``--driver``) for ``robot``; ``extra`` are the driver's own options."""
    return ServiceSpec(name, ["run", "device", "--driver", driver, "--robot", robot, *extra], alive=("device", robot))


def buttons(port: str, box: str = BOX, name: str = "buttons") -> ServiceSpec:
    """The Arduino teaching box on a serial port."""
    return ServiceSpec(name, ["run", "device", "--driver", "arduino", "--device", box, "--port", port],
                       alive=("device", box))


def aruco_camera(camera: str = CAMERA, markers: str = MARKERS, calibration: str = CALIBRATION,
                 name: str = "camera") -> ServiceSpec:
    """The pose source of a lab: an ArUco tracker on a camera, publishing ``pose/<entity>`` for every entity
    of ``markers`` (the person, the robot, the teacher), on the floor of ``calibration``."""
    return ServiceSpec(name, ["run", "tracker", "--source", "aruco", "--camera", camera, "--markers", markers,
                              "--calibration", calibration], alive=("tracker", "aruco"))


def create(port: str = CREATE_PORT, robot: str = ROBOT, body: str = BODY, name: str = "create") -> ServiceSpec:
    """A real iRobot Create on a serial port; ``--profile`` is the body it reads (docs/BODIES.md)."""
    return device("create", robot, "--port", port, "--profile", body, name=name)


def matcher(robot: str = ROBOT, leader: str = PERSON, *, teacher: str | None = None, features: str | None = None,
            data_dir: object | None = None, seed: int | None = None, name: str = "matcher") -> ServiceSpec:
    return ServiceSpec(name, ["run", "matcher", "--robot", robot, "--leader", leader, *_opt("teacher", teacher),
                              *_opt("features", features), *_opt("data-dir", data_dir), *_opt("seed", seed)],
                       alive=("matcher", robot))


def kinematics(robot: str = ROBOT, model: str = "create", leader: str | None = PERSON, name: str = "kinematics",
               body: str | None = None) -> ServiceSpec:
    return ServiceSpec(name, ["run", "kinematics", "--robot", robot, "--model", model, *_opt("leader", leader),
                              *_opt("body", body)],
                       alive=("kinematics", robot))


def motions(robot: str, *, sim_robot: str | None = None, data_dir: object | None = None,
            name: str = "motions") -> ServiceSpec:
    """The motion programs of ``robot`` (docs/MOTIONS.md), played first on ``sim_robot``."""
    return ServiceSpec(name, ["run", "motions", "--robot", robot, *_opt("sim-robot", sim_robot),
                              *_opt("data-dir", data_dir)], alive=("motions", robot))


def ui_buttons(box: str = "box", name: str = "ui", robot: str | None = None) -> ServiceSpec:
    """The teaching interaction (modes, events, LEDs) of the button box ``box``; with ``robot`` the box teaches
    that robot alone (``mode/<robot>``, ``ui/event/<robot>``: docs/WIRE.md §10.1)."""
    return ServiceSpec(name, ["run", "ui-buttons", "--device", box, *_opt("robot", robot)], alive=("ui-buttons", box))


def dashboard(http: str, name: str = "dashboard", ports: list[str] | None = None) -> ServiceSpec:
    return ServiceSpec(name, ["run", "dashboard", "--http", http], alive=("dashboard", "dashboard"),
                       ports=list(ports or []))


def pack(name: str, specs: list[ServiceSpec], loop: str = "own") -> ServiceSpec:
    """``specs`` (each an ``sbd run`` process) as one ``sbd pack`` process (docs/WIRE.md §6.7), up when every
    one of their tokens is; ``loop``: the pack's ``--loop`` (own or shared)."""
    argv = ["pack", *(["--loop", loop] if loop != "own" else [])]
    for spec in specs:
        if spec.argv[:1] != ["run"]:
            raise ValueError(f"only sbd run services can be packed, not {spec.name!r} ({spec.argv[:1]})")
        argv += ["--", *spec.argv[1:]]
    tokens = sorted(set().union(*(s.tokens for s in specs)))
    return ServiceSpec(name, argv, alive=tokens[0] if tokens else None, packed=tokens[1:])


def flag_value(argv: Sequence[str], name: str) -> str | None:
    """The value of option ``name`` (``--robot``) in a command, as ``--robot R`` or ``--robot=R``; None if absent."""
    for i, arg in enumerate(argv):
        if arg == name and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith(name + "="):
            return arg.split("=", 1)[1]
    return None


def robot_of(spec: ServiceSpec) -> str | None:
    """The ``--robot`` an ``sbd run`` spec serves, or None."""
    return flag_value(spec.argv, "--robot") if spec.argv[:1] == ["run"] else None


def pack_by_robot(specs: list[ServiceSpec]) -> list[ServiceSpec]:
    """``specs`` with each robot's services (``--robot R``, two or more) as one pack process named ``R``; the
    others as they are. The pack keeps its members' devices and ports, and the most insistent restart policy
    among them (a pack restarts together)."""
    groups: dict[str, list[ServiceSpec]] = {}
    for spec in specs:
        robot = robot_of(spec)
        if robot is not None:
            groups.setdefault(robot, []).append(spec)
    out, done = [], set()
    for spec in specs:
        robot = robot_of(spec)
        if robot is None or len(groups[robot]) < 2:
            out.append(spec)
        elif robot not in done:
            done.add(robot)
            members = groups[robot]
            packed = pack(robot, members)
            packed.profiles = sorted({p for m in members for p in m.profiles})
            packed.restart = max((m.restart for m in members), key=RESTART_ORDER.index)
            packed.devices = [d for m in members for d in m.devices]
            packed.ports = [p for m in members for p in m.ports]
            out.append(packed)
    return out


RESTART_ORDER = ("no", "on-failure", "unless-stopped", "always")  # least to most insistent


# -- graphs ---------------------------------------------------------------------------------------------------
def robot_pair(robot: str, person: str, *, data_dir: object, seed: int, suffix: str = "") -> list[ServiceSpec]:
    """A walking person and a pre-trained robot that plays against them: walker, simulated Create (where the
    demo starts it), matcher, kinematics — the unit the latency and scale benches measure."""
    return [walker(person, seed, name=f"walker{suffix}"),
            device("sim-create", robot, "--y", "-1.5", name=f"device{suffix}"),
            matcher(robot, person, features="planar", data_dir=data_dir, seed=seed, name=f"matcher{suffix}"),
            kinematics(robot, "create", person, name=f"kinematics{suffix}")]


def taught_robot(robot: str, teacher: str, box: str, *, leader: str = PERSON, features: str = "planar",
                 model: str = "create", device_args: tuple[str, ...] = ("sim-create",), data_dir: object | None = None,
                 seed: int | None = None, scoped: bool = False, suffix: str = "") -> list[ServiceSpec]:
    """A robot taught by demonstration: its device (``device_args``: the driver and its options), the matcher
    recording ``teacher`` as the robot, the kinematics, and ui-buttons on its teaching box. ``scoped``: the box
    teaches this robot alone, so that several robots of one session learn side by side (docs/WIRE.md §10.1).
    Processes are named robot, matcher, kinematics, ui (+ ``suffix``)."""
    return [device(device_args[0], robot, *device_args[1:], name=f"robot{suffix}"),
            matcher(robot, leader, teacher=teacher, features=features, data_dir=data_dir, seed=seed,
                    name=f"matcher{suffix}"),
            kinematics(robot, model, leader, name=f"kinematics{suffix}"),
            ui_buttons(box, name=f"ui{suffix}", robot=robot if scoped else None)]


def arm_chain(robot: str, body: str = "so101", *, driver: str = "sim-arm", device_args: tuple[str, ...] = (),
              suffix: str = "") -> list[ServiceSpec]:
    """An arm and its kinematics: the device (``driver``: ``sim-arm``, or ``dynamixel`` with ``device_args``
    naming its port and profile) and ``--model arm --body body``, which turns ``target/<robot>`` effector
    targets into ``cmd/<robot>`` joints (docs/ALGORITHMS.md §2.3)."""
    extra = ("--body", body) if driver == "sim-arm" else ()
    return [device(driver, robot, *extra, *device_args, name=f"arm{suffix}"),
            kinematics(robot, "arm", leader=None, body=body, name=f"kinematics{suffix}")]


ARM = "arm1"  # the robot id of the arm profile
ARM_BOX = "arm-box"  # its teaching box (or keyboard, or `sbd command … --robot arm1`)


def arm_profile() -> list[ServiceSpec]:
    """Profile ``arm``'s own services: a simulated SO-101 with its kinematics, its motion programs
    (docs/MOTIONS.md) and the owner of its mode (``mode/arm1``: typed, spoken or pressed commands)."""
    arm, kinematics_ = arm_chain(ARM)
    kinematics_.name = "arm-kinematics"  # compose's names are one namespace: "kinematics" drives the Create
    return [arm, kinematics_, motions(ARM, data_dir="data/motions"), ui_buttons(ARM_BOX, name="arm-ui", robot=ARM)]


def hardware_profile() -> list[ServiceSpec]:
    """Profile ``hardware``'s own services: the camera (the pose source: the real Create publishes only
    ``state/``), the Create 2 and its kinematics on one body (``BODY``), the teaching box. Each names the device
    it opens as a container sees it; compose's ``devices`` map the host's onto them."""
    camera = aruco_camera()
    camera.devices = [f"{CAMERA}:{CAMERA}"]
    robot = create()
    robot.devices = [f"{CREATE_PORT}:{CREATE_PORT}"]
    box = buttons(BOX_PORT)
    box.devices = [f"{BOX_PORT}:{BOX_PORT}"]
    # compose's names are one namespace: "kinematics" is the sim profile's (the original Create's body)
    return [camera, robot, kinematics(ROBOT, "create", PERSON, name="create-kinematics", body=BODY), box]


def profile(name: str) -> list[ServiceSpec]:
    """The services ``compose.yaml`` runs in profile ``name`` (``sim``, ``hardware`` or ``arm``), router first; every
    one restarts on failure, as a lab runs them."""
    sim = [walker(PERSON, seed=1),
           demonstrator("polite", seed=2),
           device("sim-create", ROBOT),
           kinematics(ROBOT, "create", PERSON)]
    shared = [matcher(ROBOT, PERSON, teacher=TEACHER, features="planar", data_dir="data/robot1"),
              ui_buttons(BOX)]
    board = dashboard(DASHBOARD_HTTP, ports=DASHBOARD_PORTS)
    own = {"sim": [*sim, *shared, board], "hardware": [*hardware_profile(), *shared, board],
           "arm": [board, *arm_profile()]}  # compose.yaml's order
    if name not in own:
        raise ValueError(f"profile: unknown profile {name!r}; known: {', '.join(own)}")
    specs = [router(), *own[name]]
    for spec in specs:
        spec.restart = "on-failure"
    return specs
