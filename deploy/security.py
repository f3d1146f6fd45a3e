"""The secure deploy profile (docs/security.md): what `telelocomotion run --secure` changes.

Every process gets the same Zenoh config file (deploy/zenoh/secure.json5: mutual TLS and
the access-control list) and the certificate of its identity from a folder made by
`telelocomotion certs`, through the environment its config loader reads
(``TELE_ZENOH__CONFIG_FILE``, ``__CERTS``, ``__IDENTITY``); the endpoints become ``tls/``.
A process's identity is its name in the plan: a service, a placement's group, ``router``;
the launcher's own node and the CLI are ``operator``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from common.config import ZenohConfig
from deploy.certs import OPERATOR
from deploy.compose import ServiceSpec

SECURE_CONFIG = Path(__file__).resolve().parent / "zenoh" / "secure.json5"


def secure_env(certs: Path, identity: str) -> dict[str, str]:
    """The variables that put one process in the secure profile."""
    return {
        "TELE_ZENOH__CONFIG_FILE": str(SECURE_CONFIG),
        "TELE_ZENOH__CERTS": str(Path(certs).resolve()),
        "TELE_ZENOH__IDENTITY": identity,
    }


def with_identities(specs: Sequence[ServiceSpec], certs: Path) -> list[ServiceSpec]:
    """Each process with the certificate named as it is (a group: the group's name)."""
    return [replace(s, environment={**s.environment, **secure_env(certs, s.name)}) for s in specs]


def operator_zenoh(connect: Sequence[str], certs: str | Path | None) -> ZenohConfig:
    """The ZenohConfig of an operator's client (the launcher's node, ``telelocomotion ctl``):
    with ``certs``, TLS as ``operator`` listening on tls/ too, else the plain default."""
    if certs is None:
        return ZenohConfig(connect=list(connect))
    return ZenohConfig(
        connect=list(connect),
        # Peers reach this session directly (gossip): a plain tcp link would carry no
        # certificate, and every node's ACL would deny what comes over it.
        listen=["tls/127.0.0.1:0"],
        config_file=str(SECURE_CONFIG),
        certs=str(Path(certs).resolve()),
        identity=OPERATOR,
    )
