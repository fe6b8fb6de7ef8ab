"""Reads ``compose.yaml``: the one description of the service graph, for containers (``docker compose``) and
for local processes (``sbd up``). Each service's ``command`` is an ``sbd …`` line.

A local run takes the file's own mappings as Docker would: ``devices`` (``HOST:CONTAINER``) put the host's path
where the command names the container's (``/dev/ttyUSB1:/dev/ttyUSB0`` runs the Create on ``/dev/ttyUSB1``), and
``ports`` (``[IP:]HOST:CONTAINER``) turn an all-interfaces bind of a container port into the host's
(``127.0.0.1:8080:8080`` serves ``--http 0.0.0.0:8080`` on ``127.0.0.1:8080``)."""
from __future__ import annotations

import dataclasses
import shlex
from pathlib import Path

import yaml

from sbd.graph import RESTART_POLICIES, ServiceSpec

ANY_HOST = ("0.0.0.0", "::", "[::]")  # a container's bind to every interface


class ComposeError(ValueError):
    pass


def load(path: str | Path) -> dict[str, ServiceSpec]:
    """All services of a compose file, in file order; ``ComposeError`` names what is wrong."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError:
        raise ComposeError(f"{path}: not found") from None
    except yaml.YAMLError as exc:
        raise ComposeError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("services"), dict):
        raise ComposeError(f"{path}: no 'services' map")
    specs = {}
    for name, body in doc["services"].items():
        if not isinstance(body, dict) or "command" not in body:
            raise ComposeError(f"{path}: service {name!r} has no command")
        command = body["command"]
        argv = shlex.split(command) if isinstance(command, str) else [str(a) for a in command]
        if not argv or argv[0] != "sbd":
            raise ComposeError(f"{path}: service {name!r}: command must start with 'sbd', got {argv[:1]}")
        restart = str(body.get("restart", "no"))
        if restart not in RESTART_POLICIES:
            raise ComposeError(f"{path}: service {name!r}: restart must be one of {', '.join(RESTART_POLICIES)}")
        profiles = body.get("profiles", [])
        if not isinstance(profiles, list):
            raise ComposeError(f"{path}: service {name!r}: profiles must be a list")
        devices = [str(d) for d in _strings(path, name, body, "devices")]
        for d in devices:
            device_pair(d, f"{path}: service {name!r}: devices")
        ports = [str(p) for p in _strings(path, name, body, "ports")]
        for p in ports:
            port_pair(p, f"{path}: service {name!r}: ports")
        specs[name] = ServiceSpec(name, argv[1:], [str(p) for p in profiles], restart, devices=devices, ports=ports)
    return specs


def _strings(path: str | Path, name: str, body: dict, field: str) -> list:
    value = body.get(field, [])
    if not isinstance(value, list) or not all(isinstance(v, (str, int)) for v in value):
        raise ComposeError(f"{path}: service {name!r}: {field} must be a list of strings")
    return value


def device_pair(text: str, where: str = "device") -> tuple[str, str]:
    """``HOST[:CONTAINER[:PERMISSIONS]]`` → (host, container), as Compose's ``devices`` and ``docker run
    --device`` read it; ``ComposeError`` names ``where``."""
    parts = text.split(":")
    if not 1 <= len(parts) <= 3 or not all(parts[:2]):
        raise ComposeError(f"{where}: {text!r} is not HOST:CONTAINER")
    return parts[0], parts[1] if len(parts) > 1 else parts[0]


def port_pair(text: str, where: str = "ports") -> tuple[str | None, str, str]:
    """``[IP:]HOST:CONTAINER`` (or ``CONTAINER``) → (ip or None, host port, container port)."""
    parts = str(text).split("/")[0].rsplit(":", 2)
    if len(parts) == 1:
        parts = [parts[0], parts[0]]
    ip = parts[0] if len(parts) == 3 else None
    host, container = parts[-2], parts[-1]
    if not (host.isdigit() and container.isdigit()):
        raise ComposeError(f"{where}: {text!r} is not [IP:]HOST:CONTAINER")
    return ip, host, container


def on_host(spec: ServiceSpec, devices: dict[str, str] | None = None) -> ServiceSpec:
    """``spec`` as it runs on this machine rather than in its container: the paths of its compose ``devices``
    replaced by the host's (``devices``: container path → host path, overriding the file's, as ``sbd up
    --device HOST:CONTAINER`` gives them), and a bind of every interface to a published port replaced by the
    host address compose publishes it on. The result's ``devices`` say which host path stands for which."""
    paths = dict(device_pair(d)[::-1] for d in spec.devices)
    paths.update({c: h for c, h in (devices or {}).items() if c in paths})
    binds = {}
    for p in spec.ports:
        ip, host, container = port_pair(p)
        for any_host in ANY_HOST:
            binds[f"{any_host}:{container}"] = f"{ip or '0.0.0.0'}:{host}"

    def local(arg: str) -> str:
        name, eq, value = arg.partition("=")
        if eq and name.startswith("--"):
            return f"{name}={local(value)}"
        return paths.get(arg, binds.get(arg, arg))

    if spec.is_router:
        return spec
    return dataclasses.replace(spec, argv=[local(a) for a in spec.argv],
                               devices=[f"{host}:{container}" for container, host in paths.items()])


def select(specs: dict[str, ServiceSpec], profiles: list[str]) -> list[ServiceSpec]:
    """Compose's rule: a service without profiles always runs; one with profiles runs if one is selected."""
    return [s for s in specs.values() if not s.profiles or set(s.profiles) & set(profiles)]


def dump(specs: list[ServiceSpec]) -> str:
    """A compose file of ``specs`` (commands, profiles, restart policies), for ``sbd up --file``."""
    services = {}
    for s in specs:
        body: dict = {}
        if s.profiles:
            body["profiles"] = list(s.profiles)
        if s.restart != "no":
            body["restart"] = s.restart
        if s.devices:
            body["devices"] = list(s.devices)
        if s.ports:
            body["ports"] = list(s.ports)
        body["command"] = shlex.join(["sbd", *s.argv])
        services[s.name] = body
    return yaml.safe_dump({"services": services}, sort_keys=False)


def localise(argv: list[str], router: str, session: str | None = None) -> list[str]:
    """Rewrite a container command for a local run: client mode against the local router (and another
    session if asked), whatever endpoints the compose file names."""
    out: list[str] = []
    skip = {"--connect", "--mode", "--listen"} | ({"--session"} if session else set())
    it = iter(argv)
    for arg in it:
        name = arg.split("=", 1)[0]
        if name in skip:
            if "=" not in arg:
                next(it, None)
            continue
        out.append(arg)
    if out and out[0] == "router":
        return ["router", "--listen", router]
    endpoints = ["--mode", "client", "--connect", router, *(["--session", session] if session else [])]
    if out and out[0] == "pack":  # the bus options are the pack's own, before its first "--"
        return ["pack", *endpoints, *out[1:]]
    return out + endpoints
