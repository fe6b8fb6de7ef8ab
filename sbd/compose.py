"""Reads ``compose.yaml``: the one description of the service graph, for containers (``docker compose``) and
for local processes (``sbd up``). Each service's ``command`` is an ``sbd …`` line."""
from __future__ import annotations

import shlex
from pathlib import Path

import yaml

from sbd.graph import RESTART_POLICIES, ServiceSpec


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
        specs[name] = ServiceSpec(name, argv[1:], [str(p) for p in profiles], restart)
    return specs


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
    out += ["--mode", "client", "--connect", router]
    if session:
        out += ["--session", session]
    return out
