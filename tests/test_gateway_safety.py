"""The haptic safety filter: limits, slew rate, ramp to zero on stale inputs / e-stop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import ConfigError, load
from common.messages import HapticFlags
from services.hmi_gateway.config import HapticLimits, HmiGatewayConfig
from services.hmi_gateway.safety import HapticSafetyFilter

LIM = HapticLimits()
EPS = 1e-9

force_values = st.one_of(
    st.floats(-200.0, 200.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0, 119.9, -80.1]),
)
step = st.fixed_dictionaries(
    {
        # elapsed time before this step: mostly 1 ms ticks, sometimes jitter or long gaps
        "dt": st.one_of(st.just(0.001), st.floats(0.0, 0.005), st.floats(0.0, 0.3)),
        "cmd": st.one_of(st.none(), st.tuples(force_values, force_values)),
        "robot": st.booleans(),  # a RobotState arrived this step
        "estop": st.booleans(),
    }
)


def _run(steps: list[dict], estop_runs: bool) -> None:
    f = HapticSafetyFilter(LIM)
    now = 0.0
    cmd = None
    cmd_time = -math.inf
    robot_time = -math.inf
    prev = np.zeros(2)
    prev_now = None
    doubt_since: float | None = None
    estop = False
    for i, s in enumerate(steps):
        now += s["dt"]
        if s["cmd"] is not None:
            cmd, cmd_time = np.array(s["cmd"]), now
        if s["robot"]:
            robot_time = now
        if estop_runs and i % 40 == 0:
            estop = s["estop"]
        out = f.step(now, cmd, cmd_time, robot_time, estop=estop)
        # 1. never beyond the limits, always finite
        assert np.isfinite(out.force).all()
        assert abs(out.force[0]) <= 120.0 + EPS and abs(out.force[1]) <= 80.0 + EPS
        # 2. never faster than the slew rate
        if prev_now is not None:
            assert (np.abs(out.force - prev) <= LIM.slew_rate * (now - prev_now) + EPS).all()
        # 3. zero within 100 ms of the doubt starting (stale > 50 ms, non-finite, e-stop)
        fresh_cmd = cmd is not None and now - cmd_time <= LIM.stale_s
        finite = cmd is not None and np.isfinite(cmd).all()
        fresh_robot = now - robot_time <= LIM.stale_s
        if fresh_cmd and finite and fresh_robot and not estop:
            doubt_since = None
        else:
            if doubt_since is None:
                # the doubt began when the oldest input crossed 50 ms, or now (e-stop, NaN)
                onsets = [now]
                if not fresh_cmd and cmd is not None:
                    onsets.append(cmd_time + LIM.stale_s)
                if not fresh_robot and math.isfinite(robot_time):
                    onsets.append(robot_time + LIM.stale_s)
                doubt_since = max(min(onsets), prev_now if prev_now is not None else 0.0)
            assert out.doubt
            if now - doubt_since >= LIM.ramp_s:
                assert not out.force.any(), (now, doubt_since, out)
        if estop:
            assert out.flags & HapticFlags.ESTOP
        prev, prev_now = out.force.copy(), now


@settings(max_examples=300, deadline=None)
@given(steps=st.lists(step, min_size=1, max_size=400))
def test_limits_slew_and_ramp_hold_for_any_command_sequence(steps: list[dict]) -> None:
    _run(steps, estop_runs=False)


@settings(max_examples=150, deadline=None)
@given(steps=st.lists(step, min_size=1, max_size=400))
def test_limits_slew_and_ramp_hold_with_estops(steps: list[dict]) -> None:
    _run(steps, estop_runs=True)


def _steady(f: HapticSafetyFilter, force, t0: float, t1: float, dt: float = 0.001):
    t = t0
    out = None
    while t < t1 - 1e-12:
        t += dt
        out = f.step(t, np.array(force), t, t)
    return t, out


def test_saturates_to_120_and_80_newtons() -> None:
    f = HapticSafetyFilter(LIM)
    _t, out = _steady(f, [500.0, -500.0], 0.0, 0.5)
    np.testing.assert_allclose(out.force, [120.0, -80.0])
    assert out.flags == 0


def test_passes_a_moderate_force_with_no_lag_once_reached() -> None:
    f = HapticSafetyFilter(LIM)
    _t, out = _steady(f, [30.0, -12.0], 0.0, 0.1)
    np.testing.assert_allclose(out.force, [30.0, -12.0])


def test_ramps_to_zero_after_the_command_goes_stale() -> None:
    f = HapticSafetyFilter(LIM)
    t, _ = _steady(f, [120.0, 80.0], 0.0, 0.2)
    last_cmd = t
    forces = []
    while t < last_cmd + 0.2:
        t += 0.001
        forces.append((t, f.step(t, np.array([120.0, 80.0]), last_cmd, t).force.copy()))
    # unchanged until 50 ms old, then down at 2000 N/s, zero before 50 + 100 ms
    held = [fx for tt, (fx, _) in forces if tt - last_cmd <= 0.0495]
    assert held and all(v == 120.0 for v in held)
    zero_at = min(tt for tt, fc in forces if not fc.any()) - last_cmd
    assert 0.05 < zero_at <= 0.15 + 1e-9
    assert zero_at == pytest.approx(0.05 + 120.0 / 2000.0, abs=0.0021)


def test_ramps_to_zero_when_the_robot_state_goes_stale() -> None:
    f = HapticSafetyFilter(LIM)
    t, _ = _steady(f, [100.0, 0.0], 0.0, 0.2)
    robot_last = t
    while t < robot_last + 0.16:
        t += 0.001
        out = f.step(t, np.array([100.0, 0.0]), t, robot_last)
    assert not out.force.any() and out.flags & HapticFlags.STALE


def test_estop_fault_and_shutdown_each_ramp_to_zero() -> None:
    for flag in ("estop", "fault", "shutdown"):
        f = HapticSafetyFilter(LIM)
        t, _ = _steady(f, [-120.0, 80.0], 0.0, 0.2)
        t_start = t
        while t < t_start + 0.1:
            t += 0.001
            out = f.step(t, np.array([-120.0, 80.0]), t, t, **{flag: True})
        assert not out.force.any(), flag


def test_nan_command_is_a_doubt_and_counted() -> None:
    f = HapticSafetyFilter(LIM)
    t, _ = _steady(f, [50.0, 50.0], 0.0, 0.1)
    out = f.step(t + 0.001, np.array([math.nan, 1.0]), t + 0.001, t + 0.001)
    assert out.doubt and out.flags & HapticFlags.STALE and f.nonfinite == 1
    assert out.force[0] == pytest.approx(48.0)  # slewing down, not jumping


def test_command_limits_may_only_lower_the_saturation() -> None:
    f = HapticSafetyFilter(LIM)
    for i in range(300):
        out = f.step(i * 1e-3, np.array([100.0, 100.0]), i * 1e-3, i * 1e-3, command_limits=[
            50.0, 500.0])  # fmt: skip
    np.testing.assert_allclose(out.force, [50.0, 80.0])


def test_a_lowered_limit_is_never_exceeded_not_even_while_slewing_down() -> None:
    f = HapticSafetyFilter(LIM)
    t, out = _steady(f, [100.0, -70.0], 0.0, 0.3)
    np.testing.assert_allclose(out.force, [100.0, -70.0])
    for _ in range(200):  # the command now says at most 50 / 30 N
        t += 0.001
        out = f.step(t, np.array([100.0, -70.0]), t, t, command_limits=[50.0, 30.0])
        assert abs(out.force[0]) <= 50.0 and abs(out.force[1]) <= 30.0, out
    np.testing.assert_allclose(out.force, [50.0, -30.0])
    for _ in range(100):  # the limit is raised again: back up at the slew rate only
        t += 0.001
        prev = out.force.copy()
        out = f.step(t, np.array([100.0, -70.0]), t, t)
        assert (np.abs(out.force - prev) <= LIM.slew_rate * 0.001 + EPS).all()


def test_config_refuses_a_slew_rate_too_slow_to_ramp_in_time() -> None:
    with pytest.raises(ConfigError, match="slew_rate"):
        load(HmiGatewayConfig, overrides=["haptic.slew_rate=500.0"], env={})
    cfg = load(HmiGatewayConfig, overrides=["haptic.slew_rate=1200.0"], env={})
    assert cfg.haptic.slew_rate == 1200.0
