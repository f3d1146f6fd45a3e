"""The secure profile (docs/security.md): certificates, mutual TLS, the access-control list.

Real routers and peers on loopback with the shipped deploy/zenoh/secure.json5 and
certificates made by `telelocomotion certs`; an attacker's session holds a valid lab
certificate of another identity and no ACL of its own (the receivers enforce it).
"""

from __future__ import annotations

import dataclasses
import json
import os
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import NameOID

from common.config import ConfigError, ZenohConfig
from common.keys import Keys
from common.runtime.client import Subscription, alive_services, control
from common.runtime.session import open_router, open_session, zenoh_config
from deploy.certs import CertsError, identities, make_certs
from deploy.security import SECURE_CONFIG, operator_zenoh
from tests.conftest import free_port, wait_until

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]
KEYS = Keys()


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    return make_certs(tmp_path_factory.mktemp("certs"), ["sim-pc", "10.0.0.2"])


@pytest.fixture
def secure_router(certs: Path) -> Iterator[str]:
    """A router with the secure profile, as `telelocomotion run --secure` starts it."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    base = ZenohConfig(config_file=str(SECURE_CONFIG), certs=str(certs), identity="router")
    router = open_router([endpoint], base=base)
    try:
        yield endpoint
    finally:
        router.close()


def peer(endpoint: str, certs: Path, identity: str, acl: bool = True) -> ZenohConfig:
    """A service's ZenohConfig under the secure profile (``acl=False``: an attacker's, with
    a certificate but without the ACL file)."""
    return ZenohConfig(
        connect=[endpoint],
        listen=["tls/127.0.0.1:0"],
        config_file=str(SECURE_CONFIG) if acl else "",
        certs=str(certs),
        identity=identity,
        connect_timeout_s=1.0,
    )


# ----------------------------------------------------------------------------------------
# certificates
# ----------------------------------------------------------------------------------------
def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_certs_are_one_per_identity_signed_by_the_lab_ca_and_name_every_host(certs) -> None:
    ca = _cert(certs / "ca.pem")
    for name in identities():
        cert = _cert(certs / f"{name}.pem")
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        cert.verify_directly_issued_by(ca)
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert {"localhost", "sim-pc"} <= set(san.get_values_for_type(x509.DNSName))
        assert {str(ip) for ip in san.get_values_for_type(x509.IPAddress)} == {
            "127.0.0.1",
            "10.0.0.2",
        }
        assert stat.S_IMODE(os.stat(certs / f"{name}.key").st_mode) == 0o600
    assert {"operator", "router", "hmi_side", "robot_side", "stack"} <= set(identities())


def test_certs_again_keeps_the_ca_and_refuses_bad_input(tmp_path) -> None:
    make_certs(tmp_path, names=["sim"])
    ca = (tmp_path / "ca.pem").read_bytes()
    make_certs(tmp_path, ["hmi-pc"], names=["pilot"])
    assert (tmp_path / "ca.pem").read_bytes() == ca
    _cert(tmp_path / "pilot.pem").verify_directly_issued_by(_cert(tmp_path / "ca.pem"))
    with pytest.raises(CertsError, match="unknown identity 'nobody'; allowed: hmi_gateway"):
        make_certs(tmp_path, names=["nobody"])
    with pytest.raises(CertsError, match="--hosts: 'a b'"):
        make_certs(tmp_path, ["a b"])


def test_certs_cli_makes_the_folder_and_fails_in_one_line(tmp_path) -> None:
    cli = [sys.executable, "-m", "deploy.cli", "certs", "--out"]
    ok = subprocess.run([*cli, str(tmp_path / "c"), "--hosts", "hmi-pc,sim-pc"],
                        cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert sorted(p.name for p in (tmp_path / "c").glob("*.pem")) == sorted(
        ["ca.pem", *(f"{n}.pem" for n in identities())]
    )
    bad = subprocess.run([*cli, str(tmp_path / "d"), "--identity", "nobody"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "unknown identity 'nobody'" in bad.stderr


# ----------------------------------------------------------------------------------------
# the Zenoh config a node builds
# ----------------------------------------------------------------------------------------
def test_no_config_file_and_no_certs_is_the_plain_config_as_before() -> None:
    conf = zenoh_config(ZenohConfig())
    assert conf.get_json("access_control/enabled") == "false"
    assert conf.get_json("transport/link/tls/enable_mtls") == "null"
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]


@pytest.mark.parametrize("name", ["peer.json5", "router.json5", "secure.json5"])
def test_the_shipped_files_load_and_the_endpoints_are_written_over_them(name) -> None:
    zc = ZenohConfig(config_file=str(ROOT / "deploy" / "zenoh" / name), connect=["tcp/1.2.3.4:5"])
    conf = zenoh_config(zc)
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/1.2.3.4:5"]
    assert json.loads(conf.get_json("mode")) == "peer"
    secure = name == "secure.json5"
    assert conf.get_json("access_control/enabled") == json.dumps(secure)


def test_certs_add_this_identitys_tls_files_and_mtls(certs) -> None:
    conf = zenoh_config(peer("tls/127.0.0.1:1", certs, "controller"))
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert tls["root_ca_certificate"] == str(certs / "ca.pem")
    assert tls["connect_certificate"] == tls["listen_certificate"] == str(certs / "controller.pem")
    assert tls["connect_private_key"] == tls["listen_private_key"] == str(certs / "controller.key")


@pytest.mark.parametrize(
    ("fields", "words"),
    [
        ({"config_file": "/nonexistent.json5"}, "zenoh.config_file: no file /nonexistent.json5"),
        ({"certs": "/tmp"}, "zenoh.certs and zenoh.identity go together"),
        ({"identity": "sim"}, "zenoh.certs and zenoh.identity go together"),
        ({"certs": "/nonexistent", "identity": "sim"}, "zenoh.certs: no file /nonexistent/ca.pem"),
    ],
)
def test_bad_security_settings_fail_in_one_line(fields, words) -> None:
    with pytest.raises(ConfigError) as err:
        zenoh_config(ZenohConfig(**fields))
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_acl_knows_every_identity_and_a_group_as_its_members() -> None:
    from deploy.certs import SERVICES
    from deploy.placement import PLACEMENTS

    acl = json.loads(zenoh.Config.from_file(str(SECURE_CONFIG)).get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    subjects = {s["id"]: set(s["cert_common_names"]) for s in acl["subjects"]}
    assert subjects["lab"] == set(identities())
    for service in SERVICES:
        groups = {g for table in PLACEMENTS.values() for g, members in table if service in members}
        assert subjects[service] == {service, *groups}, service
    rules = {r["id"] for r in acl["rules"]}
    assert {r for p in acl["policies"] for r in p["rules"]} == rules  # none left unused


# ----------------------------------------------------------------------------------------
# authentication
# ----------------------------------------------------------------------------------------
def test_a_session_without_a_lab_certificate_cannot_connect(secure_router, certs, tmp_path):
    plain = ZenohConfig(connect=[secure_router.replace("tls/", "tcp/")], connect_timeout_s=1.0)
    with pytest.raises(zenoh.ZError):
        open_session(plain)
    # TLS that trusts the lab CA, but shows no certificate of its own (mTLS refuses it)
    no_cert = zenoh_config(dataclasses.replace(plain, connect=[secure_router], listen=[]))
    ca = json.dumps(str(certs / "ca.pem"))
    no_cert.insert_json5("transport/link/tls/root_ca_certificate", ca)
    with pytest.raises(zenoh.ZError):
        zenoh.open(no_cert)
    # a certificate of the right name from another CA
    other = make_certs(tmp_path / "other", names=["reference"])
    with pytest.raises(zenoh.ZError):
        open_session(peer(secure_router, other, "reference"))
    # the control: the lab's own certificate connects
    with open_session(peer(secure_router, certs, "reference")):
        pass


# ----------------------------------------------------------------------------------------
# the access-control list
# ----------------------------------------------------------------------------------------
def _wait_for(pred, timeout: float = 5.0) -> bool:
    return wait_until(pred, timeout)


def test_only_the_reference_may_put_the_haptic_command(secure_router, certs) -> None:
    with (
        open_session(peer(secure_router, certs, "hmi_gateway")) as gateway,
        open_session(peer(secure_router, certs, "pilot", acl=False)) as attacker,
        open_session(peer(secure_router, certs, "reference", acl=False)) as reference,
    ):
        haptic = Subscription(gateway, KEYS.haptic)
        health = Subscription(gateway, KEYS.health("pilot"))
        got: list[bytes] = []
        pilot_health: list[bytes] = []

        def exchange() -> bool:
            attacker.put(KEYS.haptic, b"attacker")
            attacker.put(KEYS.health("pilot"), b"health")  # what the pilot may put
            reference.put(KEYS.haptic, b"reference")
            got.extend(p for _, p in haptic.drain_raw())
            pilot_health.extend(p for _, p in health.drain_raw())
            return bool(got) and bool(pilot_health)

        # Both senders reach the gateway (its health arrives), then keep sending a while.
        assert _wait_for(exchange), (got, pilot_health)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            exchange()
        assert got and set(got) == {b"reference"}, got
        haptic.undeclare()
        health.undeclare()


def test_only_the_operator_may_call_the_gateways_control(secure_router, certs, make_cfg):
    from services.hmi_gateway.config import HmiGatewayConfig, UdpConfig
    from services.hmi_gateway.node import HmiGatewayNode

    cfg = make_cfg(HmiGatewayConfig, udp=UdpConfig(bind_host="127.0.0.1", bind_port=0))
    cfg = dataclasses.replace(
        cfg,
        zenoh=peer(secure_router, certs, "hmi_gateway"),
        timing=dataclasses.replace(cfg.timing, mode="realtime"),
    )
    node = HmiGatewayNode(cfg)
    node.start()
    try:
        with (
            open_session(operator_zenoh([secure_router], certs)) as operator,
            open_session(peer(secure_router, certs, "pilot", acl=False)) as attacker,
        ):
            assert control(operator, KEYS, "hmi_gateway", "estop", timeout=5.0)["ok"]
            # The attacker reaches the gateway (its token), but its request is dropped there.
            assert _wait_for(lambda: "hmi_gateway" in alive_services(attacker, KEYS, 0.3))
            reply = control(attacker, KEYS, "hmi_gateway", "clear_estop", timeout=1.5)
            assert reply == {"ok": False, "error": "no reply from hmi_gateway within 1.5 s"}
            assert node.core.estop
            assert control(operator, KEYS, "hmi_gateway", "clear_estop", timeout=5.0)["ok"]
            assert not node.core.estop
        # `telelocomotion ctl --certs DIR` is an operator too
        cli = [sys.executable, "-m", "deploy.cli", "ctl", "hmi_gateway", "estop",
               "--router", secure_router, "--certs", str(certs)]  # fmt: skip
        proc = subprocess.run(cli, cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0 and json.loads(proc.stdout)["estop"], proc.stdout + proc.stderr
        assert node.core.estop
    finally:
        node.stop()
        node.join()


# ----------------------------------------------------------------------------------------
# the whole stack
# ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_secure_stack_steps_in_place_in_lockstep(tmp_path) -> None:
    from collections import Counter

    from common.recording import read_records

    out = tmp_path / "secure"
    cmd = [sys.executable, "-m", "deploy.cli", "run", "--secure", "--scenario", "step-in-place",
           "--placement", "split", "--out", str(out), "--quiet"]  # fmt: skip
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=240)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout + proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"] == "done" and not metrics["fell"], metrics
    assert json.loads((out / "run.json").read_text())["secure"] is True
    assert (out / "certs" / "ca.pem").is_file()
    assert "listening on tls/127.0.0.1:" in (out / "logs" / "router.log").read_text()
    # Every service's data, health and events reached the recorder through the ACL.
    kinds = Counter(r.kind for r in read_records(out / "session.mcap"))
    for kind in ("RobotState", "MotorCommand", "Reference", "HumanState", "HapticCommand",
                 "ControllerStatus", "Health", "Event"):  # fmt: skip
        assert kinds[kind] > 0, kinds
    services = {r.data["service"] for r in read_records(out / "session.mcap") if r.kind == "Health"}
    assert {"sim", "controller", "reference", "hmi_gateway", "pilot", "recorder"} <= services
    print(f"secure step-in-place (split): {wall:.1f} s wall, rtf {metrics['rtf']:.2f}")


def test_run_from_a_secure_run_is_secure_again(tmp_path) -> None:
    from deploy.run_folder import from_run

    record = {"kind": "run", "mode": "lockstep", "secure": True, "engage_at_s": 0.0}
    (tmp_path / "run.json").write_text(json.dumps(record))
    (tmp_path / "scenario.toml").write_text("")
    assert from_run(tmp_path)["secure"] is True
    (tmp_path / "run.json").write_text(json.dumps({**record, "secure": False}))
    assert from_run(tmp_path)["secure"] is False


@pytest.mark.slow
def test_up_secure_then_status_and_ctl_as_the_operator(tmp_path) -> None:
    from deploy.launcher import STACK_FILE

    if STACK_FILE.exists():
        pytest.skip(f"a stack is up in this checkout ({STACK_FILE})")
    port = free_port()
    out = tmp_path / "up"
    cli = [sys.executable, "-m", "deploy.cli"]

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([*cli, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)

    up = run("up", "--secure", "--pilot", "--router", f"tcp/127.0.0.1:{port}", "--out", str(out),
             "--set", "all.timing.rt_priority=0")  # fmt: skip
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        router = f"tls/127.0.0.1:{port}"  # --secure turned the tcp/ endpoint to tls/
        assert f"--router {router} --certs {out / 'certs'}" in up.stdout
        status = run("status", "--router", router, "--certs", str(out / "certs"), "--wait", "3")
        assert status.returncode == 0, status.stdout + status.stderr
        rows = {line.split()[0]: line.split()[1] for line in status.stdout.splitlines()[1:7]}
        assert rows == dict.fromkeys(
            ["controller", "hmi_gateway", "pilot", "recorder", "reference", "sim"], "yes"
        ), status.stdout
        ctl = run("ctl", "reference", "status", "--router", router, "--certs", str(out / "certs"))
        assert ctl.returncode == 0 and json.loads(ctl.stdout)["ok"], ctl.stdout + ctl.stderr
    finally:
        down = run("down")
    assert down.returncode == 0, down.stdout + down.stderr
