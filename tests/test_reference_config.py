"""ReferenceConfig through the one loader; the entry point; a non-finite result is held."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError, load
from common.messages import HapticFlags, HumanState
from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore
from tests.conftest import walking_core

ROOT = Path(__file__).resolve().parents[1]


def test_defaults_and_overrides_load():
    cfg = load(
        ReferenceConfig, overrides=["foothold.lateral_gain=0.5", 'scaling.velocity="dcm"'], env={}
    )
    assert cfg.foothold.lateral_gain == 0.5 and cfg.scaling.velocity == "dcm"
    assert cfg.standstill.stale_timeout_s == 0.1
    assert cfg.foothold.max_step is None  # -> robot_model.max_step (0.5 m)
    cfg = load(ReferenceConfig, overrides=["phase.swing_on_z=0.01"], env={})
    assert ReferenceCore(cfg).swing_on_z == 0.01


@pytest.mark.parametrize(
    "override",
    ['scaling.velocity="sideways"', "bilateral.k_sagittal=true", "step_timing.bogus=1"],
)
def test_bad_config_is_a_clear_error(override):
    with pytest.raises(ConfigError) as exc:
        load(ReferenceConfig, overrides=[override], env={})
    assert override.split("=")[0].split(".")[-1] in str(exc.value)


def test_inverted_thresholds_are_refused():
    cfg = load(ReferenceConfig, overrides=["phase.swing_on_z=0.002"], env={})
    with pytest.raises(ValueError, match="swing_on_z"):
        ReferenceCore(cfg)


def test_entry_point_help():
    out = subprocess.run(
        [sys.executable, "-m", "services.reference", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and "--mode" in out.stdout


def test_a_non_finite_result_holds_the_last_reference():
    core = walking_core()
    good = core.step(HumanState(tick=0), None, 0, 0.0)
    core.hwr.x_plus = math.nan  # corrupt the state as a bug would
    out = core.step(HumanState(tick=1), None, 1, 0.001)
    assert out.reference.tick == 1 and np.array_equal(out.reference.com_pos, good.reference.com_pos)
    assert out.haptic.flags & HapticFlags.FAULT and np.all(out.haptic.force == 0.0)
    assert ("fault", {"reason": "non-finite reference"}) in out.events
    assert core.nonfinite == 1
    again = core.step(HumanState(tick=2), None, 2, 0.002)
    assert again.events == [] and core.nonfinite == 2  # one fault event per episode


@pytest.mark.parametrize(
    "key", ["margin_s", "cop_heel_x", "cop_toe_x", "cop_inset_y", "polygon_margin"]
)
def test_a_negative_dsp_hold_value_is_refused(key):
    with pytest.raises(ConfigError, match=rf"dsp_hold\.{key} = -0\.01: allowed values: >= 0"):
        load(ReferenceConfig, overrides=[f"dsp_hold.{key}=-0.01"], env={})
