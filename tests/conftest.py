"""Shared fixtures and helpers: a real Zenoh router on a free loopback port, configs that use
it, and reference cores engaged from the start for tests of walking."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from services.reference.config import ReferenceConfig
    from services.reference.core import ReferenceCore

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def pytest_collection_modifyitems(config, items) -> None:
    """Under pytest-xdist, a test marked ``alone`` is skipped with the reason: sharing the
    machine with another worker is what makes it fail (`make test` runs them in a second,
    serial pass)."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    skip = pytest.mark.skip(reason="marked alone: needs the machine to itself; run without -n")
    for item in items:
        if item.get_closest_marker("alone"):
            item.add_marker(skip)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    """A Zenoh router in this process; yields its endpoint (tcp/127.0.0.1:PORT)."""
    from common.runtime.session import open_router

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router([endpoint])
    try:
        yield endpoint
    finally:
        router.close()


@pytest.fixture
def zenoh_cfg(router_endpoint: str):
    """A ZenohConfig for a peer of the test router (connects to it, listens on its own port)."""
    from common.config import ZenohConfig

    return ZenohConfig(connect=[router_endpoint], listen=["tcp/127.0.0.1:0"])


@pytest.fixture
def make_cfg(zenoh_cfg):
    """make_cfg(ConfigClass, **overrides) -> a config wired to the test router."""
    import dataclasses

    def make(cls, **fields):
        cfg = cls(**fields)
        return dataclasses.replace(cfg, zenoh=dataclasses.replace(zenoh_cfg))

    return make


# A realtime run on a host that did not give the stack its 1 kHz: the sim missed more than
# this share of its periods (a good host: 0.00-0.1 %, docs/results.md). A fall there is the
# host's, not the code's: such a run is reported as xfail with the share, not as a pass.
HOST_MISSED_SHARE = 0.03


def xfail_if_host_starved(failed: bool, missed_share: float | None, what: str = "") -> None:
    share = missed_share or 0.0
    if failed and share > HOST_MISSED_SHARE:
        pytest.xfail(
            f"{what}failed with {share:.1%} of the sim's 1 ms periods missed: the host did not "
            f"give the realtime stack its CPU (> {HOST_MISSED_SHARE:.0%}; docs/results.md, "
            "'Realtime, eleventh session')"
        )


def wait_until(pred, timeout: float = 5.0) -> bool:
    """Poll ``pred`` every 20 ms until it holds (True) or ``timeout`` s pass (False)."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


# -- Reference cores for tests of walking: engaged from the start (no operator, no robot) --
def walking_config(cfg: ReferenceConfig | None = None) -> ReferenceConfig:
    """Engaged at the pilot's first tick, with or without a robot state, no ramp (the
    stack's reference waits for an operator's engage, the pilot standing and the robot)."""
    from services.reference.config import ReferenceConfig

    cfg = cfg if cfg is not None else ReferenceConfig()
    cfg.engage.auto = True
    cfg.engage.min_dsp_s = 0.0
    cfg.engage.max_pilot_speed = cfg.engage.max_pilot_lateral_speed = 1e9
    cfg.engage.require_robot = False
    cfg.engage.ramp_s = cfg.engage.blend_s = 0.0
    return cfg


def walking_core(cfg: ReferenceConfig | None = None) -> ReferenceCore:
    from services.reference.core import ReferenceCore

    return ReferenceCore(walking_config(cfg))
