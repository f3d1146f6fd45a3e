"""Reference generator: core tick, Eq. 14 fit, and LIP helpers (measures, never asserts)."""

from __future__ import annotations

import time

import numpy as np

from bench import Row, row, time_us
from common import lip
from common.messages import HumanState, RobotState
from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore
from services.reference.step_timing import StepTimeFit, swing_z_start


def _pilot_states(n: int, x_h: float) -> list[HumanState]:
    """Stepping in place (Eq. 14 swings, alternating feet), like tests/test_reference_core."""
    t_ssp, t_dsp, z_cl, w = 0.25, 0.075, 0.06, 0.175
    out = []
    for k in range(n):
        t = k * 0.001
        tc = t % (2 * (t_ssp + t_dsp))
        first = tc < t_ssp + t_dsp
        tp = tc if first else tc - (t_ssp + t_dsp)
        feet = np.array([[0.0, w / 2, 0.0], [0.0, -w / 2, 0.0]])
        if tp >= t_dsp:
            feet[1 if first else 0, 2] = lip.swing_z(tp - t_dsp, t_ssp, z_cl)
        out.append(
            HumanState(
                tick=k,
                com_pos=np.array([x_h, 0.02 * np.sin(np.pi * t / 0.325)]),
                com_vel=np.array([0.0, 0.02 * np.pi / 0.325 * np.cos(np.pi * t / 0.325)]),
                foot_pos=feet,
            )
        )
    return out


def _tick_samples(n: int = 6000) -> tuple[list[float], list[float], list[float]]:
    core = ReferenceCore(ReferenceConfig())
    humans = _pilot_states(n, lip.p1_xh_for_speed(0.2, core.omega_h, 0.2, 0.125))
    robot = RobotState(
        com_pos=np.array([0.0, 0.0, 0.58]),
        com_vel=np.array([0.1, 0.0, 0.0]),
        foot_pos=np.array([[0.0, 0.126, 0.0], [0.0, -0.126, 0.0]]),
    )
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    step_us, full_us, cpu_us = [], [], []
    for k, h in enumerate(humans):
        c0 = cpu()
        t0 = clock()
        out = core.step(h, robot, k, k * 0.001)
        t1 = clock()
        c1 = cpu()
        out.reference.to_bytes()
        out.haptic.to_bytes()
        t2 = clock()
        if k >= 500:  # after warm-up
            step_us.append((t1 - t0) / 1e3)
            full_us.append((t2 - t0) / 1e3)
            cpu_us.append((c1 - c0) / 1e3)
    return step_us, full_us, cpu_us


def _fit(n_samples: int) -> StepTimeFit:
    fit = StepTimeFit(0.0, 0.25, 0.06)
    t0 = swing_z_start(0.007, 0.25, 0.06)
    fit.begin(0.007, 0.27, 0.055)
    rng = np.random.default_rng(0)
    for i in range(n_samples):
        t = i * 0.001
        fit.add(t, lip.swing_z(t - t0, 0.25, 0.06) + rng.normal(0.0, 0.001))
    return fit


def run() -> list[Row]:
    rows: list[Row] = []
    step_us, full_us, cpu_us = _tick_samples()
    rows.append(row("reference core.step (walking, 1 kHz)", step_us, target="<= 100 us p50"))
    rows.append(row("reference core.step + encode Reference/HapticCommand", full_us))
    rows.append(row("reference core.step, thread CPU", cpu_us, note="CPU, not wall time"))
    for n in (50, 150):
        fit = _fit(n)
        fit.refit()
        rows.append(row(f"Eq. 14 LM refit, {n} samples (warm)", time_us(fit.refit, n=500)))

        def cold(fit=fit) -> None:
            fit.p[:] = (swing_z_start(0.007, 0.27, 0.055), 0.27, 0.055)
            fit.refit()

        rows.append(row(f"Eq. 14 LM refit, {n} samples (cold start)", time_us(cold, n=300)))
    from scipy.optimize import least_squares

    fit = _fit(150)
    t, z = fit._t[: fit.n].copy(), fit._z[: fit.n].copy()
    p0 = np.array([swing_z_start(0.007, 0.27, 0.055), 0.27, 0.055])
    rows.append(
        row(
            "scipy least_squares(method='lm'), 150 samples",
            time_us(
                lambda: least_squares(lambda p: StepTimeFit.model(t, p) - z, p0, method="lm"),
                n=100,
                warmup=5,
            ),
            note="for comparison; not used on the 1 kHz path",
        )
    )
    w = lip.lip_omega(9.81, 1.05)
    rows.append(
        row(
            "lip.deadbeat_step + p1_target_hlip + ssp_flow",
            time_us(
                lambda: lip.deadbeat_step(
                    *lip.ssp_flow(0.01, 0.2, w, 0.2),
                    *lip.p1_target_hlip(0.1, w, 0.2, 0.1),
                    w,
                    0.2,
                    0.1,
                ),
                n=5000,
            ),
        )
    )
    return rows
