"""Mutual TLS and the router's access control, on real Zenoh sessions over loopback (docs/SECURITY.md).

Zenoh waits 100 ms after a failed TLS handshake before it accepts the next connection: a refusal is asserted
over several tries spanning more than that (``refused``), and a session that must open is retried (``opens``)."""
from __future__ import annotations

import datetime
import shutil
import stat
import time

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common.bus import PEER_REFUSED, Bus, BusConfig, TlsConfig, zenoh_config
from common.config import ConfigError
from sbd import router, security, status
from support import Collector, free_port, wait_for

SERVICES = [("kinematics", "robot1", []), ("device", "robot1", []), ("tracker", "person", []),
            ("ui-buttons", "box", []), ("dashboard", "dashboard", []), ("operator", "operator", [])]
NAMES = [security.identity(s, i) for s, i, _ in SERVICES]
RETRY_S = 0.5  # tries span this: several times Zenoh's 100 ms pause after a failed handshake


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    directory = tmp_path_factory.mktemp("certs")
    security.init(directory, identities=NAMES)
    return directory


def _open(cfg: BusConfig) -> zenoh.Session | None:
    try:
        return zenoh.open(zenoh_config(cfg))
    except zenoh.ZError:
        return None


def opens(cfg: BusConfig, within_s: float = 3.0) -> bool:
    """Whether a session opens, retrying (a failed handshake just before makes the router pause)."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        session = _open(cfg)
        if session is not None:
            session.close()
            return True
        time.sleep(0.02)
    return False


def refused(cfg: BusConfig, tries: int = 4) -> bool:
    """Whether every one of ``tries`` attempts over ``RETRY_S`` fails (one failure could be the router's pause)."""
    for _ in range(tries):
        session = _open(cfg)
        if session is not None:
            session.close()
            return False
        time.sleep(RETRY_S / tries)
    return True


class Lab:
    """A TLS router (with the ACL of ``SERVICES``) in this process and client buses by identity."""

    def __init__(self, directory, acl: bool = True) -> None:
        self.dir = directory
        self.endpoint = f"tls/127.0.0.1:{free_port()}"
        acl_file = directory / "acl-test.json"
        acl_file.write_text(__import__("json").dumps(security.acl(SERVICES)))
        self.router = Bus(router.config([self.endpoint], [], str(directory), str(acl_file) if acl else None))
        self.buses: list[Bus] = []

    def client(self, name: str, directory=None, **tls: object) -> BusConfig:
        return BusConfig(mode="client", connect=[self.endpoint], tls=security.tls_for(directory or self.dir, name, **tls))

    def bus(self, name: str) -> Bus:
        bus = Bus(self.client(name))
        self.buses.append(bus)
        return bus

    def close(self) -> None:
        for bus in self.buses:
            bus.close()
        self.router.close()


@pytest.fixture
def lab(certs):
    made = Lab(certs)
    yield made
    made.close()


def test_init_makes_a_ca_and_v3_leaves_with_private_keys(certs):
    now = datetime.datetime.now(datetime.timezone.utc)
    ca = x509.load_pem_x509_certificate((certs / "ca.crt").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is True
    for name in [security.ROUTER, *NAMES]:
        cert = x509.load_pem_x509_certificate((certs / f"{name}.crt").read_bytes())
        assert cert.version is x509.Version.v3
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        assert cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is False
        assert cert.issuer == ca.subject
        assert now - datetime.timedelta(minutes=10) < cert.not_valid_before_utc < now - datetime.timedelta(minutes=2)
        key_file = certs / f"{name}.key"
        assert stat.S_IMODE(key_file.stat().st_mode) == 0o600, name
        assert key_file.read_text().startswith("-----BEGIN PRIVATE KEY-----")  # PKCS#8, unencrypted
        serialization.load_pem_private_key(key_file.read_bytes(), password=None)
        usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.CLIENT_AUTH in usages
        assert (ExtendedKeyUsageOID.SERVER_AUTH in usages) == (name in (security.ROUTER, security.DASHBOARD))
    router_cert = x509.load_pem_x509_certificate((certs / "router.crt").read_bytes())
    sans = router_cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "localhost" in sans.get_values_for_type(x509.DNSName)
    assert [str(ip) for ip in sans.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    assert stat.S_IMODE((certs / "ca.key").stat().st_mode) == 0o600


def test_only_the_kinematics_puts_cmd_and_only_the_device_receives_it(lab):
    """The positive control and the attacks through one router: a tracker's certificate and a device's (another
    session than the subscriber's: a session's own puts reach its own subscribers locally, docs/ZENOH.md §6)
    can neither ``session.put`` nor publish ``cmd/robot1`` through a declared publisher; a subscriber of
    another identity receives nothing on ``cmd/*``; the kinematics' commands reach the device."""
    kinematics, device, tracker = lab.bus("kinematics-robot1"), lab.bus("device-robot1"), lab.bus("tracker-person")
    rogue_device = lab.bus("device-robot1")
    at_device, at_tracker = Collector(), Collector()
    device.subscribe("cmd", at_device, "robot1")
    tracker.subscribe("cmd", at_tracker, "*")
    cmd_pub = kinematics.publisher("cmd", "robot1")
    wait_for(lambda: cmd_pub.matched, 5.0, "the device's subscription announced to the kinematics")
    encode = cmd_pub._encode
    forged = {tracker: tracker.publisher("cmd", "robot1"), rogue_device: rogue_device.publisher("cmd", "robot1")}
    wait_for(lambda: forged[rogue_device].matched, 5.0, "the forged publisher sees the device's subscription")
    for t, (attacker, pub) in zip((1.0, 5.0), forged.items()):
        pub.put({"t": t, "kind": "stop"})
        attacker.session.put(attacker.keys.cmd("robot1"), encode({"t": t + 1, "kind": "stop"}))
    cmd_pub.put({"t": 3.0, "kind": "stop"})
    kinematics.session.put(kinematics.keys.cmd("robot1"), encode({"t": 4.0, "kind": "stop"}))
    at_device.wait(2, where=lambda m: m["t"] in (3.0, 4.0))
    assert sorted(m["t"] for m in at_device.messages) == [3.0, 4.0]
    # the tracker's subscription to cmd/* is denied: it holds only its own forgeries, delivered locally (on
    # Zenoh's thread: awaited, a loaded machine delivers them after the device's)
    at_tracker.wait(2)
    assert sorted(m["t"] for m in at_tracker.messages) == [1.0, 2.0]


def test_the_operator_reads_status_and_says_the_mode_but_cannot_command(lab):
    """The lab operator's tools (``sbd status``, ``sbd demo``, docs/SECURITY.md §3): ``status.collect`` lists the
    device with its status reply, a mode the operator puts reaches the device, and it reads ``cmd/*`` (every
    stream); its own ``cmd/robot1``, put or published, never reaches the device, while the kinematics' does."""
    device, kinematics, operator = lab.bus("device-robot1"), lab.bus("kinematics-robot1"), lab.bus(security.OPERATOR)
    device.queryable(device.keys.srv("device", "robot1", "status"), lambda req: {"mode": "idle"})
    device.alive_token("device", "robot1")
    modes, at_device, at_operator = Collector(), Collector(), Collector()
    device.subscribe("mode", modes)
    device.subscribe("cmd", at_device, "robot1")
    operator.subscribe("cmd", at_operator, "*")
    rows = wait_for(lambda: status.collect(operator, timeout=0.5), 5.0, "the device in sbd status")
    assert rows == [{"service": "device", "id": "robot1", "mode": "idle"}]
    forged, mode_pub = operator.publisher("cmd", "robot1"), operator.publisher("mode")
    cmd_pub = kinematics.publisher("cmd", "robot1")
    for pub in (forged, mode_pub, cmd_pub):
        wait_for(lambda: pub.matched, 5.0, "the subscriptions announced to the publishers")
    forged.put({"t": 1.0, "kind": "stop"})
    operator.session.put(operator.keys.cmd("robot1"), forged._encode({"t": 2.0, "kind": "stop"}))
    mode_pub.put({"t": 1.0, "mode": "record"})  # after the forgeries, on the same link
    cmd_pub.put({"t": 3.0, "kind": "stop"})
    modes.wait(1, where=lambda m: m["mode"] == "record")
    at_device.wait(1, where=lambda m: m["t"] == 3.0)
    at_operator.wait(1, where=lambda m: m["t"] == 3.0)  # the kinematics' command, through the router
    assert [m["t"] for m in at_device.messages] == [3.0]


def test_operator_tools_take_tls_as_the_operator(certs, tmp_path, capsys):
    """``--tls DIR`` on a tool makes every later bus the operator's; a directory without ``operator.crt`` is a
    usage error naming it; ``sbd record --tls`` is client mode and refuses ``--mode peer``."""
    from common.bus import use_security
    from sbd.record import RecordOptions

    try:
        options = security.parse_tool(RecordOptions, ["--tls", str(certs), "--out", "x.mcap"], "sbd record")
        assert options.mode == "client" and BusConfig().tls.cert == str(certs / "operator.crt")
        with pytest.raises(ConfigError, match="bypass the router's access control"):
            security.parse_tool(RecordOptions, ["--tls", str(certs), "--mode", "peer", "--out", "x"], "sbd record")
        shutil.copy(certs / "ca.crt", tmp_path / "ca.crt")  # a lab's directory without the operator's
        with pytest.raises(SystemExit):
            status.main(["--tls", str(tmp_path)])
        assert f"argument --tls: no operator.crt in {tmp_path}" in capsys.readouterr().err
    finally:
        use_security()  # the process default back to plain for the other tests
    assert BusConfig().tls is None


def test_queries_and_liveliness_follow_the_graph(lab):
    """ui-buttons may ask every status, the kinematics may not; the dashboard sees the device's token but not
    a token the tracker declares in the device's name."""
    device, ui, kinematics = lab.bus("device-robot1"), lab.bus("ui-buttons-box"), lab.bus("kinematics-robot1")
    tracker, dashboard = lab.bus("tracker-person"), lab.bus("dashboard")
    device.queryable(device.keys.srv("device", "robot1", "status"), lambda req: {"service": "device"})
    tracker.queryable(tracker.keys.srv("device", "robot1", "stop"), lambda req: {"forged": True})
    device.alive_token("device", "robot1")
    tracker.alive_token("kinematics", "robot1")  # a tracker posing as the kinematics
    seen: list[tuple[str, str, bool]] = []
    dashboard.watch_alive(lambda s, i, present: seen.append((s, i, present)))
    wait_for(lambda: ("device", "robot1", True) in seen, 5.0, "the device's token at the dashboard")
    status = wait_for(lambda: ui.query("sbd/default/srv/*/*/status", timeout=0.5), 5.0, "status replies")
    assert status == [("sbd/default/srv/device/robot1/status", {"service": "device"})]
    assert kinematics.query("sbd/default/srv/*/*/status", timeout=0.3) == []
    assert dashboard.query("sbd/default/srv/device/robot1/stop", timeout=0.3) == []
    assert ("kinematics", "robot1", True) not in seen and dashboard.alive(timeout=0.3) == [("device", "robot1")]


def test_no_certificate_another_ca_and_plain_tcp_are_refused(lab, tmp_path):
    other = tmp_path / "other"
    security.init(other, identities=["kinematics-robot1"])
    assert refused(lab.client("kinematics-robot1", other)), "a certificate of another CA"
    good = lab.client("kinematics-robot1")
    no_cert = BusConfig(mode="client", connect=[lab.endpoint],
                        tls=TlsConfig(ca=good.tls.ca, cert=str(tmp_path / "none.crt"), key=str(tmp_path / "none.key")))
    assert refused(no_cert), "no certificate"
    plain = BusConfig(mode="client", connect=[lab.endpoint.replace("tls/", "tcp/")])
    assert refused(plain), "plain tcp to the TLS port"
    assert opens(good), "the positive control"


def test_a_client_without_a_certificate_is_refused_by_mutual_tls(lab):
    """A client that trusts the CA but shows no certificate (mTLS off on its side): the router demands one."""
    conf = zenoh.Config()
    for key, value in (("mode", '"client"'), ("scouting/multicast/enabled", "false"),
                       ("connect/endpoints", f'["{lab.endpoint}"]'),
                       ("transport/link/tls", f'{{"root_ca_certificate": "{lab.dir / "ca.crt"}"}}')):
        conf.insert_json5(key, value)
    for _ in range(4):
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf)
        time.sleep(RETRY_S / 4)


def test_a_router_certificate_without_the_loopback_name_is_refused(certs, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("ca.crt", "kinematics-robot1.crt", "kinematics-robot1.key"):
        shutil.copy(certs / name, bad / name)
    now = datetime.datetime.now(datetime.timezone.utc)
    ca = security.Authority.load(certs)
    security.write_identity(bad, security.ROUTER, *ca.issue(security.ROUTER, now, server_hosts=["lab-router.example"]))
    endpoint = f"tls/127.0.0.1:{free_port()}"
    bus = Bus(router.config([endpoint], [], str(bad)))
    try:
        client = lambda verify: BusConfig(mode="client", connect=[endpoint],  # noqa: E731
                                          tls=security.tls_for(bad, "kinematics-robot1", verify))
        assert refused(client(True)), "name verification on: 127.0.0.1 is not in the certificate"
        assert opens(client(False)), "the same certificate without name verification (the control)"
    finally:
        bus.close()


def test_secure_mode_refuses_peers_and_speaks_tls_only(certs):
    tls = security.tls_for(certs, "kinematics-robot1")
    with pytest.raises(ValueError, match="bypass the router's access control"):
        zenoh_config(BusConfig(mode="peer", tls=tls))
    assert "bypass" in PEER_REFUSED
    with pytest.raises(ValueError, match="udp/127.0.0.1:7447.*tls/"):
        zenoh_config(BusConfig(mode="client", connect=["udp/127.0.0.1:7447"], tls=tls))
    with pytest.raises(security.SecurityError, match="no nobody.crt"):
        security.tls_for(certs, "nobody")
