"""Zenoh sessions: the config of DESIGN section 3's topology, TLS, the runtime, the router."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from typing import Any

import zenoh

from common import config as config_mod
from common.config import ZenohConfig


def zenoh_config(zc: ZenohConfig) -> zenoh.Config:
    """A zenoh.Config for the DESIGN section 3 topology: explicit endpoints, no multicast.

    ``zc.config_file`` is read first and these settings are written over it; ``zc.certs``
    adds this identity's TLS certificate (docs/security.md)."""
    conf = _base_config(zc.config_file)
    conf.insert_json5("mode", json.dumps(zc.mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(zc.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(zc.listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(zc.multicast_scouting))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(zc.gossip))
    if zc.mode != "router":
        # Keep retrying the router while the stack comes up, but never forever.
        conf.insert_json5("connect/timeout_ms", json.dumps(int(zc.connect_timeout_s * 1000)))
        conf.insert_json5("connect/exit_on_failure", "true")
    if zc.lowlatency:
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")
    if zc.certs or zc.identity:
        for key, value in tls_settings(zc).items():
            conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    return conf


def _base_config(path: str) -> zenoh.Config:
    if not path:
        return zenoh.Config()
    if not os.path.isfile(path):
        raise config_mod.ConfigError(f"zenoh.config_file: no file {path}")
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "invalid"
        raise config_mod.ConfigError(f"zenoh.config_file {path}: {first}") from None


def tls_settings(zc: ZenohConfig) -> dict[str, Any]:
    """transport/link/tls of a node with identity ``zc.identity`` (files of ``zc.certs``):
    its certificate on both sides of its links, the lab CA, the peer's certificate required.
    """
    if not zc.certs or not zc.identity:
        raise config_mod.ConfigError(
            "zenoh.certs and zenoh.identity go together (a folder made by "
            f"`telelocomotion certs` and one of its identities); got certs={zc.certs!r}, "
            f"identity={zc.identity!r}"
        )
    files = {
        "root_ca_certificate": os.path.join(zc.certs, "ca.pem"),
        "cert": os.path.join(zc.certs, f"{zc.identity}.pem"),
        "key": os.path.join(zc.certs, f"{zc.identity}.key"),
    }
    for path in files.values():
        if not os.path.isfile(path):
            raise config_mod.ConfigError(
                f"zenoh.certs: no file {path} (make it with `telelocomotion certs --out "
                f"{zc.certs}`)"
            )
    return {
        "root_ca_certificate": files["root_ca_certificate"],
        "listen_certificate": files["cert"],
        "listen_private_key": files["key"],
        "connect_certificate": files["cert"],
        "connect_private_key": files["key"],
        "enable_mtls": True,
    }


def open_session(zc: ZenohConfig) -> zenoh.Session:
    # The lowlatency transport with a one-thread runtime lost samples and hung a round
    # trip (seen here, zenoh 1.10.2): lowlatency keeps zenoh's default pools.
    use_runtime("" if zc.lowlatency else zc.runtime)
    return zenoh.open(zenoh_config(zc))


def use_runtime(runtime: str) -> None:
    """Configure zenoh's runtimes for this process, unless ZENOH_RUNTIME already does.

    Zenoh reads ZENOH_RUNTIME once, when its first session opens; later values are ignored.
    """
    current = os.environ.get("ZENOH_RUNTIME")
    if current == "":
        del os.environ["ZENOH_RUNTIME"]  # zenoh panics on an empty value
    if runtime and not current:
        os.environ["ZENOH_RUNTIME"] = runtime


def open_router(
    listen: Sequence[str] = ("tcp/127.0.0.1:7447",),
    lowlatency: bool | None = None,
    base: ZenohConfig | None = None,
) -> zenoh.Session:
    """A Zenoh router in this process (zenoh-python opens a session in router mode).

    ``lowlatency`` must match the peers' (default: the ZenohConfig default). ``base``: the
    rest of the router's ZenohConfig (its config file, certificate).
    """
    zc = dataclasses.replace(base or ZenohConfig(), mode="router", connect=[], listen=list(listen))
    if lowlatency is not None:
        zc.lowlatency = lowlatency
    return open_session(zc)
