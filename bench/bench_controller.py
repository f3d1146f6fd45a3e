"""Controller benchmarks (issue 5): the force-distribution QP and the whole controller tick.

QP instances are the real ones of a closed loop (sim core + controller core + scripted
reference, standing then stepping in place), so the timings are of the problems the
controller actually solves, in DSP and in SSP. Measures; never asserts.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from bench import Row, row
from common.config import load
from services.controller.config import ControllerConfig
from services.controller.core import ControllerCore
from services.controller.force_distribution_qp import CvxpyForceQP, NativeForceQP, QPProblem
from services.scripted_reference.core import ScriptedConfig, ScriptedReference
from services.sim.config import SimConfig
from services.sim.core import SimCore


def _closed_loop(seconds: float, walk_speed: float = 0.0):
    """Tick times of ControllerCore.step and the QP problems it solved."""
    cfg = load(ControllerConfig, env={})
    sim = SimCore(load(SimConfig, env={}))
    ctl = ControllerCore(cfg)
    profile = [(0.0, 0.0), (1.0, 0.0), (2.0, walk_speed)] if walk_speed else [(0.0, 0.0)]
    sref = ScriptedReference(ScriptedConfig(walk=True, profile=profile), sim.state())
    problems: list[QPProblem] = []
    solve = ctl.qp.solve

    def recording_solve(prob: QPProblem):
        problems.append(copy.deepcopy(prob))
        return solve(prob)

    ticks: list[float] = []
    qp_times: list[float] = []
    prev = ref_prev = None
    clock = time.perf_counter
    for k in range(round(seconds * 1000)):
        st = sim.state()
        record = k % 4 == 0 and k > 1000  # every 4th tick once stepping has begun
        ctl.qp.solve = recording_solve if record else solve
        t0 = clock()
        cmd, _, _ = ctl.step(st, ref_prev, k)
        t1 = clock()
        if k > 1000 and not record:
            ticks.append((t1 - t0) * 1e6)
            qp_times.append(ctl.info.qp_solve_time * 1e6)
        ref_prev = sref.step(k, prev)
        prev = st
        sim.step(cmd)
    return ticks, qp_times, problems


def run() -> list[Row]:
    ticks, qp_in_loop, problems = _closed_loop(4.0, walk_speed=0.3)
    kw = dict(w_wrench=100.0, w_du=1.0, mu=0.8, fz_max=400.0)
    native = NativeForceQP(**kw)
    oracle = CvxpyForceQP(**kw)
    clock = time.perf_counter
    nat, cvx = [], []
    iters = []
    for prob in problems:
        t0 = clock()
        res = native.solve(prob)
        nat.append((clock() - t0) * 1e6)
        iters.append(res.iterations)
    for prob in problems[:300]:
        t0 = clock()
        oracle.solve(prob)
        cvx.append((clock() - t0) * 1e6)
    speedup = np.median(cvx) / np.median(nat)
    return [
        row(
            "controller QP Clarabel native (assemble+update+solve)",
            nat,
            "us",
            target="<= 300 p50, <= 600 p99",
            note=f"median {np.median(iters):.0f} iterations",
        ),
        row("controller QP in the loop (update+solve)", qp_in_loop, "us"),
        row(
            "controller QP CVXPY (Parameters/DPP -> Clarabel)",
            cvx,
            "us",
            target=">= 5x native",
            note=f"{speedup:.1f}x slower than native",
        ),
        row(
            "controller tick (ControllerCore.step, stepping/walking)",
            ticks,
            "us",
            target="<= 700 p50, <= 1200 p99",
        ),
    ]
