"""The run report's figures: the paper's Fig. 6 (velocity tracking), Fig. 7 (DCM tracking,
haptics) and Fig. 8 (backward walking), drawn from the metrics' series.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from common.config import ServiceConfig
from deploy.metrics import DT, Series


def _target_x(events: list[dict[str, Any]], t: np.ndarray) -> np.ndarray | None:
    marks = [e for e in events if e["kind"] == "scenario" and "target_mps" in e["payload"]]
    if not marks:
        return None
    out = np.full(t.shape, np.nan)
    for i, e in enumerate(marks):
        t0 = e["tick"] * DT
        t1 = marks[i + 1]["tick"] * DT if i + 1 < len(marks) else np.inf
        x0 = e["payload"].get("target_x", 0.0)
        sel = (t >= t0) & (t < t1)
        out[sel] = x0 + e["payload"]["target_mps"] * (t[sel] - t0)
    return out


def _target_v(events: list[dict[str, Any]], t: np.ndarray) -> np.ndarray | None:
    marks = [e for e in events if e["kind"] == "scenario" and "target_mps" in e["payload"]]
    if not marks:
        return None
    out = np.zeros(t.shape)
    for e in marks:
        out[t >= e["tick"] * DT] = e["payload"]["target_mps"]
    return out


def write_figures(
    run: Path, series: dict[str, Series | None], events: list[dict[str, Any]], cfg: ServiceConfig
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot, ref, human, haptic = (series[k] for k in ("robot", "ref", "human", "haptic"))
    written = []
    if robot is None:
        return written
    x0 = robot["com_pos"][0, 0]
    tx = _target_x(events, robot.t)
    tv = _target_v(events, robot.t)
    h_r, w_r = cfg.robot_model.lip_height, cfg.omega_robot

    # Fig. 6: HWR phase diagram by target speed, robot speed vs target, stepping, position.
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    if ref is not None:
        colour = np.interp(ref.t, robot.t, tv) if tv is not None else ref.t
        sc = ax[0, 0].scatter(
            ref["hwr_state"][:, 0], ref["hwr_state"][:, 1], c=colour, s=2, cmap="viridis"
        )
        fig.colorbar(sc, ax=ax[0, 0], label="target speed [m/s]" if tv is not None else "t [s]")
    ax[0, 0].set(title="HWR phase diagram (sagittal)", xlabel="x [m]", ylabel="xdot [m/s]")
    ax[0, 1].plot(robot.t, robot["com_vel"][:, 0], lw=0.6, label="robot CoM vx")
    if tv is not None:
        ax[0, 1].plot(robot.t, tv, "k--", label="target")
    ax[0, 1].set(title="robot CoM x-velocity", xlabel="t [s]", ylabel="m/s")
    ax[0, 1].legend()
    _plot_stepping_and_position(ax[1, 0], ax[1, 1], human, robot, x0, tx)
    fig.tight_layout()
    fig.savefig(run / "fig6_velocity_tracking.png", dpi=90)
    plt.close(fig)
    written.append("fig6_velocity_tracking.png")

    # Fig. 7: normalised DCM tracking (both planes), haptic force, normalised CoP.
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    for col, (axis, plane) in enumerate(((0, "sagittal"), (1, "frontal"))):
        xi_r = (robot["com_pos"][:, axis] + robot["com_vel"][:, axis] / w_r) / h_r
        a = ax[0, col]
        a.plot(robot.t, xi_r - (xi_r[0] if axis == 0 else 0), lw=0.7, label="robot xi/h")
        if ref is not None:
            xi_d = (ref["com_pos"][:, axis] + ref["com_vel"][:, axis] / w_r) / h_r
            a.plot(ref.t, xi_d - (xi_r[0] if axis == 0 else 0), lw=0.7, label="scaled HWR xi/h")
        a.set(title=f"normalised DCM, {plane}", xlabel="t [s]")
        a.legend()
    if haptic is not None:
        ax[1, 0].plot(haptic.t, haptic["force"][:, 0], lw=0.6, label="Fx (sagittal)")
        ax[1, 0].plot(haptic.t, haptic["force"][:, 1], lw=0.6, label="Fy (frontal)")
        ax[1, 0].legend()
    ax[1, 0].set(title="haptic force on the pilot", xlabel="t [s]", ylabel="N")
    if ref is not None and human is not None:
        h_h = cfg.human.lip_height
        ax[1, 1].plot(
            human.t,
            (human["cop"][:, 1] - human["com_pos"][:, 1]) / h_h,
            lw=0.6,
            label="human (p_y - y)/h",
        )
        ax[1, 1].plot(
            ref.t,
            (ref["cop"][:, 1] - ref["com_pos"][:, 1]) / h_r,
            lw=0.6,
            label="robot ref (p_y - y)/h",
        )
        ax[1, 1].legend()
    ax[1, 1].set(title="normalised CoP (frontal)", xlabel="t [s]")
    fig.tight_layout()
    fig.savefig(run / "fig7_dcm_haptics.png", dpi=90)
    plt.close(fig)
    written.append("fig7_dcm_haptics.png")

    # Fig. 8: phase diagram by direction, swing-z prediction over one step, stepping, x.
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    if ref is not None:
        v = ref["hwr_state"][:, 1]
        fwd = v >= 0
        ax[0, 0].scatter(ref["hwr_state"][fwd, 0], v[fwd], s=2, c="tab:blue", label="forward")
        ax[0, 0].scatter(ref["hwr_state"][~fwd, 0], v[~fwd], s=2, c="tab:red", label="backward")
        ax[0, 0].legend()
    ax[0, 0].set(title="HWR phase diagram by direction", xlabel="x [m]", ylabel="xdot [m/s]")
    if ref is not None and human is not None:
        _swing_prediction(ax[0, 1], ref, human)
    ax[0, 1].set(title="swing-z fit (Eq. 14) over one step", xlabel="t [s]", ylabel="cm")
    _plot_stepping_and_position(ax[1, 0], ax[1, 1], human, robot, x0, tx)
    fig.tight_layout()
    fig.savefig(run / "fig8_backward.png", dpi=90)
    plt.close(fig)
    written.append("fig8_backward.png")
    return written


def _plot_stepping_and_position(
    a_step: Any,
    a_pos: Any,
    human: Series | None,
    robot: Series,
    x0: float,
    tx: np.ndarray | None,
) -> None:
    """The bottom row of Fig. 6 and Fig. 8: the pilot's foot heights, robot CoM x vs target."""
    if human is not None:
        a_step.plot(human.t, human["foot_pos"][:, 0, 2] * 100, lw=0.7, label="left")
        a_step.plot(human.t, human["foot_pos"][:, 1, 2] * 100, lw=0.7, label="right")
        a_step.legend()
    a_step.set(title="human stepping (foot z)", xlabel="t [s]", ylabel="cm")
    a_pos.plot(robot.t, robot["com_pos"][:, 0] - x0, label="robot CoM x")
    if tx is not None:
        a_pos.plot(robot.t, tx, "k--", label="target")
    a_pos.set(title="robot CoM x-position", xlabel="t [s]", ylabel="m")
    a_pos.legend()


def _swing_prediction(a: Any, ref: Series, human: Series) -> None:
    """A step in the middle of the run: measured swing z and the Eq. 14 curves predicted."""
    ssp = ref["phase"] == 1
    starts = np.flatnonzero(np.diff(ssp.astype(int)) == 1) + 1
    if starts.size < 3:
        return
    i0 = starts[starts.size // 2]
    ends = np.flatnonzero(~ssp[i0:])
    i1 = i0 + (ends[0] if ends.size else 50)
    t0, t1 = ref.t[i0], ref.t[i1]
    sel = (human.t >= t0 - 0.02) & (human.t <= t1 + 0.05)
    swing = int(1 - ref["stance"][i0])
    a.plot(human.t[sel] - t0, human["foot_pos"][sel, swing, 2] * 100, "k", lw=1.5, label="measured")
    for j in np.linspace(i0 + 1, i1 - 1, 4).astype(int):
        t_ssp, z_cl = ref["t_ssp"][j], ref["z_cl"][j]
        tt = np.linspace(0, t_ssp, 50)
        a.plot(
            tt,
            z_cl / 2 * (1 - np.cos(2 * math.pi * tt / t_ssp)) * 100,
            lw=0.8,
            label=f"fit at {ref.t[j] - t0:.2f} s",
        )
    a.legend(fontsize=7)
