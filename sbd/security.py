"""Security of a lab network (docs/SECURITY.md): a private CA and one certificate per service identity, the
router's access control generated from the service graph, and the ``sbd security`` command.

Everything here uses Zenoh's own mechanisms (mutual TLS, ``access_control``, ``usrpwd``) and the
``cryptography`` package for the certificates; no home-made crypto. What a session does with them is
``common.bus`` (``TlsConfig``, ``UserPassword``): this module only makes the files and the rules.

    sbd security init [--dir DIR] [--hosts H,...] [--identity NAME ...]   CA, router and service certificates
    sbd security acl [--profile P ...] [--by cert|user]                    the router's access control (JSON)
    sbd security users --dir DIR [NAME ...]                                 a usrpwd dictionary and passwords
"""
from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import os
import secrets
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence, TypeVar

from common import config
from common.bus import PEER_REFUSED, TlsConfig, UserPassword, use_security
from common.config import CommonOptions, ConfigError, option
from sbd.graph import flag_value

DEFAULT_DIR = "certs"
CA_NAME = "sbd-ca"
ROUTER = "router"                 # the router's certificate (server auth) and its ACL identity
DASHBOARD = "dashboard"           # the dashboard's identity (its id is its name)
OPERATOR = "operator"             # the lab operator's tools: sbd status, data, programs, record, demo (§3)
VALID_DAYS = 825                  # our choice: the longest leaf lifetime browsers still accept
BACKDATE = datetime.timedelta(minutes=5)  # not_valid_before a few minutes back: clocks of a lab disagree
ACL_FILE = "acl.json"             # written next to the certificates by `init` (the graph's rules)
USERS_FILE = "users.txt"          # the router's usrpwd dictionary (`users`)


O = TypeVar("O", bound=CommonOptions)


class SecurityError(ConfigError):
    """A missing or unusable certificate, key or rule; the message names the file or the identity."""


# -- identities -----------------------------------------------------------------------------------------------
def identity(service: str, instance: str) -> str:
    """The certificate common name (and usrpwd user) of a service: ``<service>-<id>``, or the bare name when
    the id is the service's name (``dashboard``)."""
    return service if instance == service else f"{service}-{instance}"


# -- certificates ---------------------------------------------------------------------------------------------
def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` readable by its owner only (0600), never briefly world-readable."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    os.chmod(path, 0o600)  # an existing file keeps its old mode through O_CREAT


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _name(common_name: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "sbd"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _san(host: str):
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


@dataclass
class Authority:
    """A private CA: its key signs every certificate of the lab."""

    key: object
    cert: object

    @classmethod
    def create(cls, now: datetime.datetime, name: str = CA_NAME) -> "Authority":
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes

        key = _key()
        cert = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(_name(name))
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - BACKDATE).not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
                .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                             key_encipherment=False, data_encipherment=False, key_agreement=False,
                                             key_cert_sign=True, crl_sign=True, encipher_only=False,
                                             decipher_only=False), critical=True)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
                .sign(key, hashes.SHA256()))
        return cls(key, cert)

    @classmethod
    def load(cls, directory: Path) -> "Authority":
        from cryptography import x509
        from cryptography.hazmat.primitives import serialization

        try:
            cert = x509.load_pem_x509_certificate((directory / "ca.crt").read_bytes())
            key = serialization.load_pem_private_key((directory / "ca.key").read_bytes(), password=None)
        except FileNotFoundError as exc:
            raise SecurityError(f"{exc.filename}: missing (sbd security init --dir {directory})") from None
        return cls(key, cert)

    def issue(self, common_name: str, now: datetime.datetime, *, server_hosts: Sequence[str] = ()) -> tuple:
        """A leaf certificate and its key: a server (``server_hosts`` are its SANs) or a client (SAN = CN,
        so it also passes a name check). CA:FALSE and v3 extensions: rustls rejects a CA or a v1 certificate
        used as a leaf."""
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes
        from cryptography.x509.oid import ExtendedKeyUsageOID

        key = _key()
        usages = [ExtendedKeyUsageOID.SERVER_AUTH] if server_hosts else []
        usages.append(ExtendedKeyUsageOID.CLIENT_AUTH)  # a router also connects to other routers
        sans = [_san(h) for h in dict.fromkeys(server_hosts or [common_name])]
        cert = (x509.CertificateBuilder().subject_name(_name(common_name)).issuer_name(self.cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - BACKDATE).not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False,
                                             key_encipherment=False, data_encipherment=False, key_agreement=True,
                                             key_cert_sign=False, crl_sign=False, encipher_only=False,
                                             decipher_only=False), critical=True)
                .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
                .add_extension(x509.SubjectAlternativeName(sans), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()),
                               critical=False)
                .sign(self.key, hashes.SHA256()))
        return cert, key


def _cert_pem(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def write_identity(directory: Path, name: str, cert, key) -> None:
    (directory / f"{name}.crt").write_bytes(_cert_pem(cert))
    _write_private(directory / f"{name}.key", _key_pem(key))


def router_hosts(hosts: Iterable[str] = ()) -> list[str]:
    """The router certificate's SANs: loopback always (a client's name check on ``tls/127.0.0.1:P``)."""
    return list(dict.fromkeys(["127.0.0.1", "localhost", *hosts]))


def init(directory: str | Path, hosts: Iterable[str] = (), identities: Iterable[str] | None = None,
         now: datetime.datetime | None = None) -> list[str]:
    """Make ``directory`` with a new CA (``ca.crt``, ``ca.key``), the router's certificate (SANs
    ``router_hosts(hosts)``), one client certificate per identity (default: every identity of the graph,
    ``graph_identities()``) and ``acl.json``, the graph's access control. Keys are unencrypted PKCS#8 PEM,
    mode 0600. An existing CA is kept (certificates issued before stay valid); returns the names written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    now = now or datetime.datetime.now(datetime.timezone.utc)
    if (directory / "ca.crt").exists():
        ca = Authority.load(directory)
    else:
        ca = Authority.create(now)
        (directory / "ca.crt").write_bytes(_cert_pem(ca.cert))
        _write_private(directory / "ca.key", _key_pem(ca.key))
    names = [ROUTER]
    write_identity(directory, ROUTER, *ca.issue(ROUTER, now, server_hosts=router_hosts(hosts)))
    for name in dict.fromkeys(identities if identities is not None else graph_identities()):
        # the dashboard also serves its page over HTTPS with its certificate: the router's host names too
        hosts_of = [name, *router_hosts(hosts)] if name == DASHBOARD else ()
        write_identity(directory, name, *ca.issue(name, now, server_hosts=hosts_of))
        names.append(name)
    (directory / ACL_FILE).write_text(json.dumps(acl(), indent=1) + "\n")
    return names


def tls_for(directory: str | Path, name: str, verify_name: bool = True) -> TlsConfig:
    """The ``TlsConfig`` of identity ``name`` from a directory ``init`` made; ``SecurityError`` naming the
    missing file (and the command that makes it)."""
    directory = Path(directory)
    files = {"ca": directory / "ca.crt", "cert": directory / f"{name}.crt", "key": directory / f"{name}.key"}
    for path in files.values():
        if not path.is_file():
            raise SecurityError(f"no {path.name} in {directory}: make it with "
                                f"`sbd security init --dir {directory} --identity {name}`")
    return TlsConfig(ca=str(files["ca"]), cert=str(files["cert"]), key=str(files["key"]), verify_name=verify_name)


# -- access control -------------------------------------------------------------------------------------------
@dataclass
class Grants:
    """What one identity may do, as key expressions under ``sbd/*/`` (any session)."""

    puts: list[str] = field(default_factory=list)        # channels it publishes
    subs: list[str] = field(default_factory=list)        # channels it subscribes to
    serves: list[str] = field(default_factory=list)      # queryables it declares
    queries: list[str] = field(default_factory=list)     # queryables it asks
    tokens: list[str] = field(default_factory=list)      # its liveliness tokens
    watches: bool = False                                 # watches alive/** (liveliness subscriber and query)


def grants(service: str, instance: str, argv: Sequence[str] = ()) -> Grants:
    """The rights of service ``service`` with id ``instance`` (``argv``: its command, for options such as the
    matcher's robot or the motions' simulated robot). Only what the service does (docs/SECURITY.md §3)."""
    if service == OPERATOR:
        return operator_grants()
    robot = flag_value(argv, "--robot") or instance
    # every service hears the session-wide mode and its robot's own (docs/WIRE.md §10.1)
    g = Grants(subs=["mode", f"mode/{robot}"], serves=[f"srv/{service}/{instance}/*"],
               tokens=[f"alive/{service}/{instance}"])
    if service == "tracker":
        g.puts += ["pose/*", "joints/*", "points/*", "pixels/*", "hand/*"]
        g.subs += ["pose/*", "joints/*"]  # a scripted teacher follows its leader; a walker avoids an entity
        if flag_value(argv, "--source") == "sim-demonstrator":
            # a scripted teacher presses its style's actions; with --robot it teaches that robot alone and puppets
            # it in imitate (docs/WIRE.md §10)
            own = flag_value(argv, "--robot")
            g.puts += [f"ui/event/{own}", f"target/{own}", f"action/{own}"] if own else ["ui/event"]
    elif service == "device":
        g.puts += [f"state/{instance}", f"pose/{instance}", f"joints/{instance}", f"touch/{instance}",
                   f"device/{instance}/button"]
        g.subs += [f"cmd/{instance}", f"action/{instance}", f"device/{instance}/led"]
    elif service == "kinematics":
        g.puts += [f"cmd/{robot}"]
        g.subs += [f"target/{robot}", f"state/{robot}", "pose/*", "joints/*", "points/*"]
    elif service == "matcher":
        g.puts += [f"target/{robot}", f"action/{robot}"]
        g.subs += ["pose/*", "joints/*", "points/*", "ui/event", f"ui/event/{robot}", f"state/{robot}"]
        # a standby takes over the active one's queryables and token (docs/WIRE.md §5.4)
        g.serves += [f"srv/matcher/{robot}/*"]
        g.tokens += [f"alive/matcher/{robot}"]
        g.queries += [f"srv/matcher/{robot}/*"]
        g.watches = True
    elif service == "ui-buttons":
        scoped = flag_value(argv, "--robot")  # a box of one robot speaks on that robot's keys only
        g.puts += [*([f"mode/{scoped}", f"ui/event/{scoped}"] if scoped else ["mode", "ui/event"]), "ui/command",
                   f"device/{instance}/led"]
        g.subs += ["mode/*", "ui/command"]
        g.subs += [f"device/{instance}/button"]
        g.queries += ["srv/*/*/status"]
        g.watches = True
    elif service == "motions":
        robots = [robot, *([flag_value(argv, "--sim-robot")] if flag_value(argv, "--sim-robot") else [])]
        g.puts += [f"program/{robot}", *[f"target/{r}" for r in robots]]
        g.subs += [*[f"state/{r}" for r in robots], *[f"joints/{r}" for r in robots], "ui/command"]
    elif service == "dashboard":
        # the teaching buttons, drag-to-demonstrate and touch; reads every stream, asks status and datasets
        g.puts += ["mode", "mode/*", "ui/event", "ui/event/*", "ui/command", "device/*/button", "pose/*", "touch/*"]
        g.subs += ["mode/*", "pose/*", "joints/*", "points/*", "target/*", "state/*", "touch/*", "program/*"]
        g.queries += ["srv/*/*/status", "srv/matcher/*/datasets", "srv/motions/*/*", "srv/device/*/poke"]
        g.watches = True
    elif service == "touch":  # shows the picked posture and goes limp for teaching: cmd of its own robot only
        g.puts += [f"cmd/{robot}"]
        g.subs += [f"touch/{robot}", f"joints/{robot}", f"state/{robot}", f"target/{robot}", f"program/{robot}"]
        g.queries += [f"srv/motions/{robot}/*"]
    elif service == "signs":
        g.puts += ["ui/command"]
        g.subs += ["hand/*"]
    elif service == "imitate":
        g.puts += [f"target/{robot}"]
        g.subs += ["points/*", f"joints/{robot}", f"state/{robot}"]
        g.queries += [f"srv/motions/{robot}/*"]
    elif service == "foxglove":  # a read-only view of the session
        g.subs += ["**"]
    return g


def operator_grants() -> Grants:
    """The lab operator's tools (docs/SECURITY.md §3): read every stream, ask every status and the matchers'
    and motions' operations (``sbd data``, ``sbd programs``, the demo's ``swap``), watch liveliness, say the
    mode and teaching events and press a teaching box's buttons (the demo); ``sbd record`` serves its own
    status. Never ``cmd``, ``target``, ``state`` or a pose: the operator teaches and watches, it does not drive."""
    return Grants(puts=["mode", "mode/*", "ui/event", "ui/event/*", "device/*/button"], subs=["**"],
                  serves=["srv/record/*/*"], tokens=["alive/record/*"],
                  queries=["srv/*/*/status", "srv/matcher/*/*", "srv/motions/*/*"], watches=True)


def spec_service(spec) -> tuple[str, str, list[str]] | None:
    """``(service, id, argv)`` of a ``ServiceSpec`` that runs a service (None for the router and other
    commands): its declared liveliness token, else what ``sbd run`` would make of its command."""
    if not spec.argv or spec.argv[0] != "run" or len(spec.argv) < 2:
        return None
    if spec.alive is not None:
        return (*spec.alive, spec.argv)
    cls, options, _ = options_for(spec.argv[1], spec.argv[2:])
    instance = cls(options)
    return instance.name, instance.id, spec.argv


def graph_services(profiles: Iterable[str] = ("sim", "hardware", "arm"),
                   specs: Iterable | None = None) -> list[tuple[str, str, list[str]]]:
    """``(service, id, argv)`` of every service of the graph's ``profiles`` (or of ``specs``), the dashboard
    and the operator's tools; one per identity."""
    from sbd import graph

    if specs is None:
        specs = [spec for name in profiles for spec in graph.profile(name)]
    out: dict[str, tuple[str, str, list[str]]] = {}
    for spec in specs:
        found = spec_service(spec)
        if found is not None:
            out.setdefault(identity(found[0], found[1]), found)
    out.setdefault(DASHBOARD, (DASHBOARD, DASHBOARD, []))
    out.setdefault(OPERATOR, (OPERATOR, OPERATOR, []))
    return list(out.values())


def graph_identities(profiles: Iterable[str] = ("sim", "hardware", "arm")) -> list[str]:
    return [identity(s, i) for s, i, _ in graph_services(profiles)]


_PUB, _SUB = ["put", "delete"], ["declare_subscriber"]


def _rule(rid: str, messages: list[str], flow: str, keys: list[str]) -> dict:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": [f"sbd/*/{k}" for k in keys]}


# What the router may tell every identity, whatever it may do itself: that a subscriber or a queryable exists
# (a declared publisher sends only once the router has announced a matching subscriber), and the queries
# addressed to its queryables. A rule matches only key expressions it includes: a wildcard subscription
# (``pose/*``) or query (``srv/*/*/status``) would not pass a rule naming one robot, so these are broad; what
# matters, the data and the queries a client sends, is checked on the way in.
EVERYONE = [_rule("everyone:interest", ["declare_subscriber", "declare_queryable"], "egress", ["**"]),
            _rule("everyone:queries", ["query"], "egress", ["srv/**"])]


def rules_for(name: str, g: Grants) -> list[dict]:
    """Zenoh ``access_control`` rules for one identity: ``put`` in on what it publishes; ``declare_subscriber``
    in and ``put`` out on what it subscribes to; ``declare_queryable`` and ``reply`` in on its queryables;
    ``query`` in and ``reply`` out on what it asks; its liveliness tokens in; with ``EVERYONE`` (docs/SECURITY.md
    §3)."""
    rules = []
    if g.puts:
        rules += [_rule(f"{name}:put", _PUB, "ingress", g.puts)]
    if g.subs:
        rules += [_rule(f"{name}:sub", _SUB, "ingress", g.subs), _rule(f"{name}:sub-data", _PUB, "egress", g.subs)]
    if g.serves:
        rules += [_rule(f"{name}:serve", ["declare_queryable", "reply"], "ingress", g.serves)]
    if g.queries:
        rules += [_rule(f"{name}:query", ["query"], "ingress", g.queries),
                  _rule(f"{name}:query-reply", ["reply"], "egress", g.queries)]
    if g.tokens:
        rules += [_rule(f"{name}:token", ["liveliness_token"], "ingress", g.tokens)]
    if g.watches:
        rules += [_rule(f"{name}:watch", ["declare_liveliness_subscriber", "liveliness_query"], "ingress",
                        ["alive/**"]),
                  _rule(f"{name}:watch-tokens", ["liveliness_token", "reply"], "egress", ["alive/**"])]
    return rules


def acl(services: Iterable[tuple[str, str, Sequence[str]]] | None = None, by: str = "cert") -> dict:
    """The router's ``access_control`` for ``services`` (``(service, id, argv)``; default the graph's):
    default deny, one subject per identity (by certificate common name, or by usrpwd user name)."""
    services = graph_services() if services is None else services
    return acl_of({identity(s, i): grants(s, i, argv) for s, i, argv in services}, by)


def acl_of(rights: dict[str, Grants], by: str = "cert") -> dict:
    """``access_control`` giving each identity (name → ``Grants``) its rights and nothing else."""
    if by not in ("cert", "user"):
        raise SecurityError(f"acl: by must be cert or user, got {by!r}")
    rules, subjects, policies = list(EVERYONE), [], []
    for name, g in rights.items():
        own = rules_for(name, g)
        rules += own
        subjects.append({"id": name, ("cert_common_names" if by == "cert" else "usernames"): [name]})
        policies.append({"id": name, "rules": [r["id"] for r in [*EVERYONE, *own]], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def load_acl(path: str | Path) -> dict:
    """An ``access_control`` table from a JSON file (what ``sbd security acl`` prints)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SecurityError(f"acl file {path}: not found") from None
    except json.JSONDecodeError as exc:
        raise SecurityError(f"acl file {path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("rules"), list):
        raise SecurityError(f"acl file {path}: expected a map with 'rules', 'subjects' and 'policies'")
    return data


# -- user/password --------------------------------------------------------------------------------------------
def write_users(path: str | Path, names: Iterable[str]) -> dict[str, str]:
    """A usrpwd dictionary (``user:password`` lines, 0600) with a new random password per name; returns them."""
    passwords = {n: secrets.token_urlsafe(18) for n in names}
    _write_private(Path(path), "".join(f"{n}:{p}\n" for n, p in passwords.items()).encode())
    return passwords


def read_password(path: str | Path) -> str:
    try:
        text = Path(path).read_text().strip()
    except FileNotFoundError:
        raise SecurityError(f"password file {path}: not found") from None
    if not text:
        raise SecurityError(f"password file {path}: empty")
    return text


# -- sbd run --tls ------------------------------------------------------------------------------------------
@dataclass
class SecurityOptions:
    """``sbd run``'s security flags, and the ``[security]`` table of its ``--config`` file (same names)."""

    tls: str | None = option(None, "secure mode: mutual TLS with the certificates of this directory (sbd "
                             "security init); client mode only", metavar="DIR")
    verify_name: bool = option(True, "check that the router's certificate names the host connected to")
    auth_user: str | None = option(None, "usrpwd user name (default: the service's identity, e.g. kinematics-robot1)")
    password_file: str | None = option(None, "file holding the usrpwd password (docs/SECURITY.md §4)",
                                       metavar="FILE")

    @property
    def enabled(self) -> bool:
        return self.tls is not None or self.password_file is not None


SECURITY_FIELDS = {"tls", "verify_name", "auth_user", "password_file"}


def options_for(service: str, argv: Sequence[str]) -> tuple[type, CommonOptions, SecurityOptions]:
    """``registry.options_for`` with the security flags and the ``[security]`` table: the class, its options
    and the security options. Secure mode is client mode: ``--mode peer`` is refused (``PEER_REFUSED``); no
    ``--mode`` at all means client."""
    from sbd import registry

    entry = registry.chooser(service)
    cls = registry.resolve(service, registry.chosen_name(entry, argv) if entry else None)
    parser = argparse.ArgumentParser(prog=f"sbd run {service}", description=cls.__doc__)
    config.add_arguments(parser, cls.Options)
    config.add_arguments(parser.add_argument_group("security (docs/SECURITY.md)"), SecurityOptions)
    cli = vars(parser.parse_args(list(argv)))
    own = {k: cli.pop(k) for k in list(cli) if k in SECURITY_FIELDS}
    source = cli.get("config") or ""
    file_values = config.load_toml(source) if source else {}
    table = file_values.pop("security", {})
    if not isinstance(table, dict):
        raise ConfigError(f"option 'security' in {source}: expected a table, got {type(table).__name__}")
    sec = config.from_mapping(SecurityOptions, table, source, prefix="security.")
    sec = config.from_mapping(SecurityOptions, {**vars(sec), **own})
    return cls, _build_secure(cls.Options, cli, file_values or None, source, sec.enabled, sec.tls is not None), sec


def _build_secure(cls: type[O], cli: dict, file_values: dict | None, source: str, secure: bool, tls: bool) -> O:
    """``config.build``, where secure mode is client mode: no ``--mode`` (flag or file) means client, and
    ``--mode peer`` with TLS is refused (``PEER_REFUSED``)."""
    if secure and "mode" not in cli and "mode" not in (file_values or {}):
        cli["mode"] = "client"
    options = config.build(cls, cli, file_values, source)
    if tls and options.mode != "client":
        raise ConfigError(f"option 'mode': {PEER_REFUSED}")
    return options


def credentials(sec: SecurityOptions, name: str) -> tuple[TlsConfig | None, UserPassword | None]:
    """The TLS and usrpwd settings of identity ``name`` (``SecurityError`` naming a missing file)."""
    tls = tls_for(sec.tls, name, sec.verify_name) if sec.tls is not None else None
    usrpwd = UserPassword(sec.auth_user or name, read_password(sec.password_file)) if sec.password_file else None
    return tls, usrpwd


# -- the operator's tools: --tls DIR -----------------------------------------------------------------------
class _OperatorTls(argparse.Action):
    """``--tls DIR``: from here on every bus this process opens is the operator's (``DIR/operator.crt``, mutual
    TLS, client mode); a missing certificate is a usage error naming the file and the ``init`` that makes it."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, value: object,
                 option_string: str | None = None) -> None:
        try:
            use_security(tls_for(str(value), OPERATOR))
        except SecurityError as exc:
            raise argparse.ArgumentError(self, str(exc)) from None
        setattr(namespace, self.dest, value)


def add_operator_tls(parser: argparse.ArgumentParser) -> None:
    """``--tls DIR`` on a tool of the lab operator (``sbd status``, ``data``, ``programs``, ``record``, ``demo``):
    secure mode with the operator's identity (docs/SECURITY.md §3); ``args.tls`` is DIR, or None."""
    parser.add_argument("--tls", metavar="DIR", action=_OperatorTls, default=None,
                        help="secure mode: mutual TLS as the lab operator, with DIR/operator.crt (sbd security "
                             "init --dir DIR); client mode only")


def parse_tool(cls: type[O], argv: Sequence[str], prog: str, description: str | None = None) -> O:
    """``config.parse`` for a tool built on ``CommonOptions`` (``sbd record``), with ``--tls DIR`` (the
    operator's identity; secure mode is client mode)."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    config.add_arguments(parser, cls)
    add_operator_tls(parser)
    cli = vars(parser.parse_args(list(argv)))
    tls = cli.pop("tls") is not None
    file_values = config.load_toml(cli["config"]) if cli.get("config") else None
    return _build_secure(cls, cli, file_values, cli.get("config", ""), tls, tls)


# -- the command ----------------------------------------------------------------------------------------------
def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd security", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    p_init = sub.add_parser("init", help="a private CA, the router's certificate, one per service identity")
    p_init.add_argument("--dir", default=DEFAULT_DIR, help=f"where (default {DEFAULT_DIR}/)")
    p_init.add_argument("--hosts", default="", help="the router's other names or addresses, comma-separated "
                        "(127.0.0.1 and localhost always)")
    p_init.add_argument("--identity", action="append", default=[], metavar="NAME",
                        help="another identity, repeatable (e.g. kinematics-robot2)")
    p_acl = sub.add_parser("acl", help="print the router's access control for the graph (JSON)")
    p_acl.add_argument("--profile", action="append", default=[], help="graph profile, repeatable "
                       "(default: sim, hardware and arm)")
    p_acl.add_argument("--by", choices=("cert", "user"), default="cert",
                       help="identify clients by certificate common name or by usrpwd user name")
    p_users = sub.add_parser("users", help="a usrpwd dictionary for the router and one password file per name")
    p_users.add_argument("--dir", default=DEFAULT_DIR)
    p_users.add_argument("names", nargs="*", help="user names (default: every identity of the graph)")
    args = parser.parse_args(argv)
    if args.what == "init":
        hosts = [h.strip() for h in args.hosts.split(",") if h.strip()]
        names = init(args.dir, hosts, [*graph_identities(), *args.identity])
        print(f"{args.dir}/: ca.crt, {len(names)} certificates ({', '.join(names)}) and {ACL_FILE}\n"
              f"router:   sbd router --tls {args.dir} --acl {args.dir}/{ACL_FILE} --listen tls/0.0.0.0:7447\n"
              f"services: sbd run <service> --tls {args.dir} --connect tls/ROUTER:7447   (or: sbd up --tls "
              f"{args.dir})\ntools:    sbd status|data|programs|record|demo --tls {args.dir} (the operator: "
              f"reads everything, sets the mode, never commands a robot)\n"
              f"keep ca.key offline once every certificate is made")
        return 0
    if args.what == "acl":
        services = graph_services(args.profile or ("sim", "hardware", "arm"))
        print(json.dumps(acl(services, by=args.by), indent=1))
        return 0
    directory = Path(args.dir)
    directory.mkdir(parents=True, exist_ok=True)
    names = args.names or graph_identities()
    passwords = write_users(directory / USERS_FILE, names)
    for name, password in passwords.items():
        _write_private(directory / f"{name}.password", password.encode())
    print(f"{directory / USERS_FILE}: {len(passwords)} users; each service: --password-file "
          f"{directory}/<identity>.password; router: sbd router --users {directory / USERS_FILE}", file=sys.stdout)
    return 0
