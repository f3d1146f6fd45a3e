"""Touchdown synchrony: robot touchdown vs the pilot's (the Reference's SSP -> DSP), in the
one-process loop (docs/controller.md, "Touchdown timing")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.config import load
from common.messages import Phase
from deploy.closed_loop import run_scenario
from deploy.metrics import touchdown_sync
from deploy.settings import read_settings_file
from services.controller.config import ControllerConfig

PROFILES = Path(__file__).resolve().parents[1] / "deploy" / "profiles"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def _touchdown_offsets_ms(res) -> np.ndarray:
    """Robot touchdown tick (controller ssp -> dsp) minus the nearest pilot touchdown tick
    (the Reference the controller used goes SSP -> DSP), per robot touchdown."""
    a = res.trace.arrays()
    st = a["ctl_state"]
    ph = a["ref_phase"]
    robot = np.nonzero((st[:-1] == "ssp") & (st[1:] == "dsp"))[0] + 1
    pilot = np.nonzero((ph[:-1] == Phase.SSP) & (ph[1:] == Phase.DSP))[0] + 1
    out = []
    for k in robot:
        j = int(np.argmin(np.abs(pilot - k)))
        if abs(pilot[j] - k) < 150:
            out.append(k - pilot[j])
    return np.asarray(out, dtype=float) * res.dt * 1e3


def _profile_overrides(name: str) -> list[str]:
    """The controller's settings of a deploy/profiles file, as --config reads it."""
    settings = read_settings_file(PROFILES / f"{name}.toml")
    return [setting for service, setting in settings if service == "controller"]


@pytest.mark.parametrize(
    ("overrides", "lo", "hi"),
    [
        ([], -45.0, -25.0),  # default: lands ~34 ms early
        (["swing.touchdown_descent=0", "swing.touchdown_speed=0.3"], -12.0, 4.0),
    ],
    ids=["default", "land-at-s-1"],
)
def test_robot_touchdown_vs_pilot(overrides, lo, hi):
    cfg = load(ControllerConfig, overrides=overrides, env={})
    res = run_scenario("velocity-tracking", max_s=12.0, controller=cfg)
    assert not res.fell
    d = _touchdown_offsets_ms(res)
    assert len(d) >= 20
    assert lo <= float(np.median(d)) <= hi, f"median {np.median(d):.1f} ms"


def test_the_land_with_pilot_profile_lands_with_the_default_pilot():
    """#15's synchrony (p50 <= 10 ms, p99 <= 25 ms) over the whole velocity-tracking, with
    deploy/profiles/land-with-pilot.toml (the defaults land ~35 ms early)."""
    res = run_scenario(
        "velocity-tracking", overrides={"controller": _profile_overrides("land-with-pilot")}
    )
    assert not res.fell
    sync = touchdown_sync(res.events)
    assert sync["n"] >= 100
    assert sync["p50"] <= 10.0 and sync["p99"] <= 25.0, sync
