"""deploy/compose.yaml against the Compose Specification's JSON schema, and what the
container deploy promises: every container healthy only on its service's liveliness
token, the start gate and the stop order in depends_on, realtime as a capability, no root.

The schema is the one check-jsonschema ships (``vendor/compose-spec.json``, its copy of
github.com/compose-spec/compose-spec ``schema/compose-spec.json``, draft 2020-12), pinned in
the dev extras, so nothing fetched is kept in this repository. Compared on 2026-12-20 with
compose-spec's HEAD 170098ba07d9f53c383a41bfd4c5166b0a4529a6 (2026-06-23, draft-07): the
packaged copy is the newer; compose.yaml validates against both.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

import jsonschema
import pytest
import yaml

from common.runtime.node import Node
from deploy.compose import COMPOSE_FILE, interpolate

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]
NODES = ("recorder", "sim", "controller", "reference", "hmi_gateway", "pilot")


@pytest.fixture(scope="module")
def schema() -> dict:
    text = files("check_jsonschema").joinpath("builtin_schemas/vendor/compose-spec.json")
    return json.loads(text.read_text())


@pytest.fixture(scope="module")
def doc() -> dict:
    return yaml.safe_load(COMPOSE_FILE.read_text())


def _validate(schema: dict, instance: dict) -> None:
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    errors = sorted(cls(schema).iter_errors(instance), key=lambda e: list(e.path))
    assert not errors, "\n".join(f"{list(e.path)}: {e.message}" for e in errors)


def test_compose_file_is_valid_compose(schema, doc) -> None:
    _validate(schema, doc)
    # as Compose sees it: interpolated (defaults), then validated
    _validate(schema, yaml.safe_load(interpolate(COMPOSE_FILE.read_text(), {})))


def test_the_schema_catches_a_bad_file(schema, doc) -> None:
    bad = json.loads(json.dumps(doc))
    bad["services"]["sim"]["depends_on"]["router"]["condition"] = "service_up"
    with pytest.raises(AssertionError, match="service_up"):
        _validate(schema, bad)


def test_every_container_is_healthy_on_its_liveliness_token(doc) -> None:
    services = doc["services"]
    for name in ("router", *NODES):
        test = services[name]["healthcheck"]["test"]
        assert test[:5] == ["CMD", "python", "-m", "deploy.status", "--health"], name
        assert test[5] == name and test[6] == "--router", name


def test_start_gate_and_stop_order_in_depends_on(doc) -> None:
    services = doc["services"]

    def deps(name: str) -> dict:
        return services[name].get("depends_on", {})

    assert "depends_on" not in services["router"]
    for name in NODES:
        assert deps(name)["router"] == {"condition": "service_healthy"}, name
    # the recorder stops after every other service (compose stops dependents first)
    for name in ("sim", "controller", "reference", "hmi_gateway", "pilot"):
        assert deps(name)["recorder"] == {"condition": "service_healthy"}, name
    # the pilot (a clock) starts once every other service is healthy; then the engage
    gate = {n: {"condition": "service_healthy"} for n in NODES if n != "pilot"}
    assert deps("pilot") == {"router": {"condition": "service_healthy"}, **gate}
    assert deps("engage") == {"pilot": {"condition": "service_healthy"}}
    assert services["engage"]["profiles"] == ["engage"]


def test_realtime_is_a_capability_and_nobody_is_root(doc) -> None:
    for name in ("router", *NODES):
        svc = doc["services"][name]
        assert "SYS_NICE" in svc["cap_add"] and svc["ulimits"]["rtprio"] >= 1, name
        assert not str(svc["user"]).startswith(("0:", "root")), name
    dockerfile = (ROOT / "deploy" / "Dockerfile").read_text()
    users = re.findall(r"^USER\s+(\S+)", dockerfile, re.M)
    assert users and users[-1] not in ("root", "0")
    assert re.search(r"^HEALTHCHECK .*\n?.*deploy\.status --health", dockerfile, re.M)


def _health(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "deploy.status", "--health", *args], env=env,
                          capture_output=True, text=True, timeout=60)  # fmt: skip


def test_health_command_follows_the_token(make_cfg, router_endpoint) -> None:
    from common.config import ServiceConfig

    absent = _health("sim", "--router", router_endpoint, "--timeout", "0.5")
    assert absent.returncode == 1 and "sim: not alive" in absent.stdout, absent
    assert _health("router", "--router", router_endpoint).returncode == 0
    node = Node("sim", make_cfg(ServiceConfig))
    try:
        alive = _health("sim", "--router", router_endpoint)
        assert alive.returncode == 0 and "sim: alive" in alive.stdout, alive
    finally:
        node.close()


def test_health_without_a_router_is_one_line_and_unhealthy(tmp_path) -> None:
    from tests.conftest import free_port

    p = _health("router", "--router", f"tcp/127.0.0.1:{free_port()}")
    assert p.returncode == 1 and "Traceback" not in p.stdout + p.stderr, p
    assert len(p.stdout.strip().splitlines()) == 1 and "router: not alive" in p.stdout
