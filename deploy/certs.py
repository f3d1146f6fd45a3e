"""`telelocomotion certs`: a lab certificate authority and one certificate per identity.

Zenoh's TLS transport with mutual authentication (docs/security.md) needs, on every node,
the CA's certificate and the node's own certificate and key. The access-control list of
deploy/zenoh/secure.json5 tells the nodes apart by the certificate's common name, so a
certificate names an *identity* (a service, a placement's group of services, the router, or
``operator`` for the launcher and the CLI), not a host: a service keeps its certificate
wherever a placement puts it. Each certificate lists every lab host (``--hosts``) as a
subject alternative name, as zenoh checks the name of the host it connects to.

Files in ``--out``: ``ca.pem`` and ``ca.key`` (the CA; keep the key off the lab hosts, it
signs new identities), ``<identity>.pem`` and ``<identity>.key`` for each identity. A folder
that already has a CA keeps it: running again adds hosts or identities under the same CA.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from deploy.placement import PLACEMENTS
from deploy.settings import SERVICE_CONFIGS

SERVICES = tuple(SERVICE_CONFIGS)
ROUTER = "router"
OPERATOR = "operator"  # the launcher's control client and `telelocomotion ctl|status|estop`
# Every host name a certificate always carries: one-host runs connect to 127.0.0.1.
LOCAL_NAMES = ("localhost", "127.0.0.1")
CA_NAME = "telelocomotion lab CA"


def identities() -> tuple[str, ...]:
    """Every identity the ACL knows: the services, each placement group, router, operator."""
    groups = [g for table in PLACEMENTS.values() for g, _ in table]
    return (*SERVICES, *dict.fromkeys(groups), ROUTER, OPERATOR)


class CertsError(ValueError):
    """A certificate request that cannot be made (one line)."""


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _alt_name(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),  # a service starts unattended
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(pem)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _validity(days: int) -> tuple[datetime.datetime, datetime.datetime]:
    now = datetime.datetime.now(datetime.UTC)
    # An hour back: two lab hosts whose clocks differ a little still accept a fresh one.
    return now - datetime.timedelta(hours=1), now + datetime.timedelta(days=days)


_CA_USAGE = x509.KeyUsage(
    digital_signature=False,
    content_commitment=False,
    key_encipherment=False,
    data_encipherment=False,
    key_agreement=False,
    key_cert_sign=True,
    crl_sign=True,
    encipher_only=False,
    decipher_only=False,
)
_BOTH_SIDES = x509.ExtendedKeyUsage(
    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
)


def _load_or_make_ca(out: Path, days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    cert_path, key_path = out / "ca.pem", out / "ca.key"
    if cert_path.exists() and key_path.exists():
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise CertsError(f"{key_path}: not an EC key made by `telelocomotion certs`")
        return x509.load_pem_x509_certificate(cert_path.read_bytes()), key
    key = ec.generate_private_key(ec.SECP256R1())
    start, end = _validity(days)
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(CA_NAME))
        .issuer_name(_name(CA_NAME))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_CA_USAGE, critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    _write_key(key_path, key)
    _write_cert(cert_path, cert)
    return cert, key


def issue(
    out: Path,
    identity: str,
    hosts: Sequence[str],
    ca: tuple[x509.Certificate, ec.EllipticCurvePrivateKey],
    days: int,
) -> Path:
    """``<out>/<identity>.pem`` and ``.key``: CN = identity, SAN = hosts (+ localhost)."""
    ca_cert, ca_key = ca
    key = ec.generate_private_key(ec.SECP256R1())
    start, end = _validity(days)
    names = list(dict.fromkeys([*LOCAL_NAMES, *hosts]))
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(identity))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName([_alt_name(h) for h in names]), False)
        # Every node both listens (server) and connects (client) on its TLS links.
        .add_extension(_BOTH_SIDES, critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    _write_key(out / f"{identity}.key", key)
    _write_cert(out / f"{identity}.pem", cert)
    return out / f"{identity}.pem"


def make_certs(
    out: str | Path,
    hosts: Iterable[str] = (),
    names: Iterable[str] | None = None,
    days: int = 365,
) -> Path:
    """The CA (kept if ``out`` has one) and a certificate for each identity of ``names``
    (default: every identity). Returns ``out``."""
    out = Path(out)
    hosts = [h.strip() for h in hosts if h.strip()]
    for h in hosts:
        if any(c in h for c in " /,:") and not _is_ip(h):
            raise CertsError(f"--hosts: {h!r} is not a host name or an IP address")
    wanted = list(identities() if names is None else names)
    unknown = [n for n in wanted if n not in identities()]
    if unknown:
        raise CertsError(f"unknown identity {unknown[0]!r}; allowed: {', '.join(identities())}")
    if days < 1:
        raise CertsError(f"--days must be >= 1, got {days}")
    out.mkdir(parents=True, exist_ok=True)
    ca = _load_or_make_ca(out, days)
    for name in wanted:
        issue(out, name, hosts, ca, days)
    return out


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the CA and certs")
    p.add_argument(
        "--hosts",
        default="",
        metavar="HOST,HOST",
        help="the lab hosts' names and addresses the services listen on, comma separated "
        "(localhost and 127.0.0.1 are always in), e.g. hmi-pc,sim-pc,192.168.1.10",
    )
    p.add_argument(
        "--identity",
        action="append",
        metavar="NAME",
        help=f"only this identity (repeatable; default all: {', '.join(identities())})",
    )
    p.add_argument("--days", type=int, default=365, help="validity [days]")


def main(args: argparse.Namespace) -> int:
    try:
        out = make_certs(args.out, args.hosts.split(","), args.identity, args.days)
    except CertsError as exc:
        print(f"telelocomotion certs: {exc}", file=sys.stderr)
        return 2
    names = args.identity or identities()
    print(f"certs: CA {out / 'ca.pem'}; {len(names)} identities: {', '.join(names)}")
    return 0
