"""The run report: metrics.json, figures (the paper's Fig. 6-8) and report.md from a run folder.

`telelocomotion report RUN` rewrites it from RUN/session.mcap and RUN/events.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.config import ServiceConfig
from telelocomotion.runs import SESSION, Run, load_run

DT = 0.001


@dataclass
class Series:
    """One message kind as arrays indexed by tick."""

    tick: np.ndarray
    fields: dict[str, np.ndarray]
    log_ns: np.ndarray | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    @property
    def t(self) -> np.ndarray:
        return self.tick * DT

    def __len__(self) -> int:
        return int(self.tick.size)


def _series(table: np.ndarray | None, names: tuple[str, ...]) -> Series | None:
    """The ticked rows (tick >= 0) of a load_run table, in tick order, as float arrays."""
    if table is None:
        return None
    table = table[table["tick"] >= 0]
    if not table.size:
        return None
    fields = {name: table[name].astype(float) for name in names if name in table.dtype.names}
    return Series(table["tick"].astype(float), fields)


def _events(run: Path, recorded: list[dict[str, Any]]) -> list[dict[str, Any]]:
    path = run / "events.json"
    if path.exists():
        events = json.loads(path.read_text())
        if events:
            return events
    return recorded


def compute_metrics(
    run: Run, events: list[dict[str, Any]], cfg: ServiceConfig
) -> tuple[dict[str, Any], dict[str, Series | None]]:
    tables = run.tables
    robot = _series(tables.get("robot/state"), ("com_pos", "com_vel", "qpos", "fallen"))
    ref = _series(
        tables.get("reference"),
        (
            "com_pos",
            "com_vel",
            "hwr_state",
            "hwr_target",
            "phase",
            "stance",
            "s",
            "t_ssp",
            "z_cl",
            "cop",
            "force_ff",
            "foothold",
            "step_index",
        ),
    )
    human = _series(tables.get("human/state"), ("com_pos", "com_vel", "cop", "foot_pos"))
    # What the gateway sent (after its safety filter) when recorded; else the command.
    sent = tables.get("human/haptic_sent")
    commanded = tables.get("human/haptic")
    sent = sent if sent is not None and sent.size else None
    haptic = _series(commanded if sent is None else sent, ("force",))
    haptic_cmd = _series(commanded, ("force",))
    status = _series(
        tables.get("controller/status"), ("qp_status", "qp_solve_time", "tick_compute_time")
    )
    m: dict[str, Any] = {}
    h_r, w_r = cfg.robot_model.lip_height, cfg.omega_robot
    if robot is not None and len(robot):
        x = robot["com_pos"][:, 0]
        m["sim_time_s"] = float(robot.tick[-1] * DT)
        m["distance_x_m"] = float(x[-1] - x[0])
        m["final_x_m"] = float(x[-1] - x[0])
        m["max_backward_m"] = float(max(0.0, x[0] - x.min()))
        m["max_forward_m"] = float(max(0.0, x.max() - x[0]))
        m["min_torso_height_m"] = float(robot["qpos"][:, 2].min())
        m["fell"] = bool(robot["fallen"].any()) or any(e["kind"] == "fall" for e in events)
    else:
        m.update(
            sim_time_s=0.0,
            distance_x_m=0.0,
            final_x_m=0.0,
            max_backward_m=0.0,
            min_torso_height_m=0.0,
            fell=any(e["kind"] == "fall" for e in events),
        )
    m["segments"] = _segments(events, robot)
    m["stop_overshoot_m"] = _stop_overshoot(m["segments"], robot)
    m["dcm_error_rms"] = _dcm_errors(robot, ref, h_r, w_r)
    m["touchdown_sync_ms"] = _touchdown_sync(events)
    if haptic is not None and len(haptic):
        mag = np.linalg.norm(haptic["force"], axis=1)
        m["haptic_force_N"] = {"peak": float(mag.max()), "rms": float(np.sqrt(np.mean(mag**2)))}
    else:
        m["haptic_force_N"] = {"peak": 0.0, "rms": 0.0}
    faults = [e for e in events if e["kind"] == "fault"]
    m["faults"] = len(faults)
    m["fault_reasons"] = sorted({str(e["payload"].get("reason", "")) for e in faults})
    m["packets_rejected"] = _rejected(tables.get("health/hmi_gateway"))
    m["sim_ticks_missed_share"] = _ticks_missed(tables.get("health/sim"), m["sim_time_s"])
    if status is not None and len(status):
        solved = status["qp_status"] == 0
        m["qp_solved_share"] = float(solved.mean())
        m["qp_solve_ms"] = _pcts(status["qp_solve_time"] * 1e3)
        m["controller_tick_ms"] = _pcts(status["tick_compute_time"] * 1e3)
    if haptic_cmd is not None and len(haptic_cmd):
        mag = np.linalg.norm(haptic_cmd["force"], axis=1)
        m["haptic_command_N"] = {"peak": float(mag.max()), "rms": float(np.sqrt(np.mean(mag**2)))}
    m["haptic_source"] = "commanded" if sent is None else "sent"
    series = {"robot": robot, "ref": ref, "human": human, "haptic": haptic}
    return m, series


def _m_or_dash(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} m"


def _pcts(v: np.ndarray) -> dict[str, float]:
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99))}


def _segments(events: list[dict[str, Any]], robot: Series | None) -> list[dict[str, Any]]:
    marks = [e for e in events if e["kind"] == "scenario"]
    segs = []
    for i, e in enumerate(marks):
        if e["payload"].get("state") not in ("start", "segment"):
            continue
        target = e["payload"].get("target_mps")
        if target is None:
            continue
        t0 = e["tick"] * DT
        t1 = marks[i + 1]["tick"] * DT if i + 1 < len(marks) else None
        seg: dict[str, Any] = {"target_mps": float(target), "t0": t0, "t1": t1}
        if "target_x" in e["payload"]:
            seg["target_x"] = float(e["payload"]["target_x"])
        if robot is not None and len(robot) and t1 is not None and t1 > t0:
            x = robot["com_pos"][:, 0]
            # The robot needs a couple of steps to reach each speed (deadbeat: two steps),
            # so the mean is taken over the segment after its first second.
            a = min(t0 + 1.0, 0.5 * (t0 + t1))
            xa, xb = np.interp([a, t1], robot.t, x)
            seg["mean_mps"] = float((xb - xa) / (t1 - a))
            seg["mean_from"] = a
        segs.append(seg)
    return segs


def _stop_overshoot(segments: list[dict[str, Any]], robot: Series | None) -> float | None:
    """How far the robot went past the target's last stop, in the direction the target was
    moving, after it stopped [m] (None: no moving segment followed by another, no robot)."""
    if robot is None or not len(robot):
        return None
    ends = [
        (seg, nxt)
        for seg, nxt in itertools.pairwise(segments)
        if seg["target_mps"] != 0.0 and seg["t1"] is not None and "target_x" in nxt
    ]
    if not ends:
        return None
    seg, nxt = ends[-1]
    x = robot["com_pos"][:, 0] - robot["com_pos"][0, 0]
    return past_stop(robot.t, x, seg["t1"], nxt["target_x"], seg["target_mps"])


def past_stop(t: Any, x: Any, t_stop: float, stop_x: float, speed: float) -> float | None:
    """The farthest ``x`` (per sample at times ``t``) went past ``stop_x`` after ``t_stop``,
    in the direction of ``speed`` (the target's before it stopped) [m]; None: no sample."""
    after = np.asarray(t) >= t_stop
    if not after.any():
        return None
    direction = math.copysign(1.0, speed)
    return max(0.0, float(np.max(direction * (np.asarray(x)[after] - stop_x))))


def _dcm_errors(robot: Series | None, ref: Series | None, h: float, w: float) -> dict[str, float]:
    if robot is None or ref is None or len(ref) < 2 or len(robot) < 2:
        return {"sagittal": float("nan"), "frontal": float("nan")}
    out = {}
    for axis, name in ((0, "sagittal"), (1, "frontal")):
        xi_r = (robot["com_pos"][:, axis] + robot["com_vel"][:, axis] / w) / h
        xi_d = (ref["com_pos"][:, axis] + ref["com_vel"][:, axis] / w) / h
        xi_d_at = np.interp(robot.tick, ref.tick, xi_d)
        keep = (robot.tick >= ref.tick[0]) & (robot.tick <= ref.tick[-1])
        err = xi_r[keep] - xi_d_at[keep]
        out[name] = float(np.sqrt(np.mean(err**2))) if err.size else float("nan")
    return out


def _touchdown_sync(events: list[dict[str, Any]]) -> dict[str, float]:
    pilot = [e for e in events if e["kind"] == "touchdown" and e["source"] == "reference"]
    # The reference names the foot that landed by the new stance side; the robot by side.
    pilot = [
        {**e, "payload": {"side": e["payload"].get("side", e["payload"].get("stance"))}}
        for e in pilot
    ]
    robot = [e for e in events if e["kind"] == "touchdown" and e["source"] in ("controller", "sim")]
    if not pilot or not robot:
        return {"p50": float("nan"), "p99": float("nan"), "n": 0}
    diffs = []
    robot_ticks: dict[Any, np.ndarray] = {}
    for side in {e["payload"].get("side") for e in robot}:
        robot_ticks[side] = np.array(
            sorted(e["tick"] for e in robot if e["payload"].get("side") == side)
        )
    for e in pilot:
        ticks = robot_ticks.get(e["payload"].get("side"))
        if ticks is None or ticks.size == 0:
            continue
        j = int(np.argmin(np.abs(ticks - e["tick"])))
        d = (ticks[j] - e["tick"]) * DT * 1e3
        if abs(d) < 250.0:  # farther than half a step: not the same touchdown
            diffs.append(abs(d))
    if not diffs:
        return {"p50": float("nan"), "p99": float("nan"), "n": 0}
    return {**_pcts(np.array(diffs)), "n": len(diffs)}


def _ticks_missed(health: np.ndarray | None, sim_time_s: float) -> float | None:
    """Realtime: the share of the sim's 1 ms periods its pacer missed (overruns: periods
    it woke too late for; it steps them on return, ``sim.max_catch_up_ticks``, so sim time
    keeps the wall clock, but the controller's command was held over them); None in
    lockstep."""
    if health is None or not health.size or sim_time_s <= 0.0:
        return None
    missed = float(health[-1]["counters"].get("overruns", 0))  # the sim's last Health
    stepped = sim_time_s / DT  # caught-up periods included
    return min(1.0, missed / stepped)


def _rejected(health: np.ndarray | None) -> dict[str, int]:
    """From the gateway's last Health."""
    counters = health[-1]["counters"] if health is not None and health.size else {}
    by_reason = {
        k.removeprefix("rejected_"): int(v)
        for k, v in counters.items()
        if k.startswith("rejected_") and v
    }
    return {
        "total": int(counters.get("packets_rejected", sum(by_reason.values()))),
        "by_reason": by_reason,
    }


# ----------------------------------------------------------------------------------------
# Figures
# ----------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------
def recorded_mode(run: Path) -> str:
    """The mode the run folder's services ran in: run.json's, else the sim's resolved
    config (config/sim.toml), else "unknown" (never a guess that reads as a fact)."""
    try:
        mode = json.loads((run / "run.json").read_text()).get("mode")
        if mode:
            return str(mode)
    except (OSError, ValueError):
        pass
    try:
        return str(tomllib.loads((run / "config" / "sim.toml").read_text())["timing"]["mode"])
    except (OSError, ValueError, KeyError):
        return "unknown"


def write_report(run: Path, **meta: Any) -> dict[str, Any]:
    run = Path(run)
    cfg = ServiceConfig()
    recording = load_run(run) if (run / SESSION).exists() else Run(run, {}, {})
    events = _events(run, recording.events)
    metrics, series = compute_metrics(recording, events, cfg)
    scenario = meta.get("scenario")
    if scenario is None:
        starts = [e for e in events if e["kind"] == "scenario" and e["payload"].get("name")]
        scenario = starts[0]["payload"]["name"] if starts else run.name
    wall = float(meta.get("wall_time_s", float("nan")))
    metrics = {
        "scenario": scenario,
        "mode": meta.get("mode") or recorded_mode(run),
        "sim_time_s": metrics.pop("sim_time_s"),
        "wall_time_s": wall,
        "rtf": _rtf(recording.tables.get("robot/state")),
        **metrics,
        "exit_codes": meta.get("exit_codes", {}),
        "cpu_s": meta.get("cpu_s", {}),
        "end_reason": meta.get("reason", ""),
    }
    (run / "metrics.json").write_text(json.dumps(_json_clean(metrics), indent=2))
    figures = write_figures(run, series, events, cfg) if series.get("robot") else []
    (run / "report.md").write_text(_markdown(metrics, figures))
    return metrics


def _json_clean(value: Any) -> Any:
    """NaN (a figure that could not be computed) becomes null: metrics.json is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_clean(v) for v in value]
    return value


def _rtf(states: np.ndarray | None) -> float:
    """Sim time over wall time while the robot ran (from the recorder's receive times)."""
    if states is None or len(states) < 2:
        return float("nan")
    ticks, times = states["tick"].tolist(), states["recv_ns"].tolist()
    return (ticks[-1] - ticks[0]) * DT / max((times[-1] - times[0]) * 1e-9, 1e-9)


def _markdown(m: dict[str, Any], figures: list[str]) -> str:
    lines = [f"# Run report: {m['scenario']} ({m['mode']})", ""]
    lines += [
        "| figure of merit | value |",
        "|---|---|",
        f"| end | {m.get('end_reason', '')} |",
        f"| sim time / wall time | {m['sim_time_s']:.2f} s / {m['wall_time_s']:.1f} s "
        f"(RTF {m['rtf']:.2f}) |",
        f"| distance walked (signed, CoM x) | {m['distance_x_m']:+.2f} m |",
        f"| max backward / max forward | {m['max_backward_m']:.2f} m / "
        f"{m.get('max_forward_m', 0.0):.2f} m |",
        f"| past the target's last stop | {_m_or_dash(m.get('stop_overshoot_m'))} |",
        f"| fell | {m['fell']} |",
        f"| min torso height | {m['min_torso_height_m']:.3f} m |",
        f"| normalised DCM error RMS (sag / front) | {m['dcm_error_rms']['sagittal']:.4f} / "
        f"{m['dcm_error_rms']['frontal']:.4f} |",
        f"| touchdown sync robot vs pilot p50 / p99 | {m['touchdown_sync_ms']['p50']:.1f} / "
        f"{m['touchdown_sync_ms']['p99']:.1f} ms |",
        f"| haptic force sent peak / RMS | {m['haptic_force_N']['peak']:.1f} / "
        f"{m['haptic_force_N']['rms']:.1f} N ({m.get('haptic_source', '')}) |",
        f"| faults | {m['faults']} {', '.join(m.get('fault_reasons', []))} |",
        f"| packets rejected | {m['packets_rejected']['total']} "
        f"{m['packets_rejected']['by_reason'] or ''} |",
    ]
    if "qp_solved_share" in m:
        lines.append(f"| QP solved | {100 * m['qp_solved_share']:.3f} % of ticks |")
    if m.get("mode") == "realtime" and m.get("sim_ticks_missed_share") is not None:
        lines.append(
            "| sim 1 ms periods missed, stepped late (realtime) | "
            f"{100 * m['sim_ticks_missed_share']:.2f} % |"
        )
        lines.append(
            f"| QP solve p50 / p99 | {m['qp_solve_ms']['p50']:.3f} / "
            f"{m['qp_solve_ms']['p99']:.3f} ms |"
        )
        lines.append(
            f"| controller tick p50 / p99 | {m['controller_tick_ms']['p50']:.3f} / "
            f"{m['controller_tick_ms']['p99']:.3f} ms |"
        )
    if m.get("cpu_s"):
        cpu = ", ".join(
            f"{k} {v:.1f}" for k, v in sorted(m["cpu_s"].items(), key=lambda kv: -kv[1])
        )
        lines.append(f"| CPU seconds per process | {cpu} |")
    if m["segments"]:
        lines += ["", "| segment target | mean speed | from | to |", "|---|---|---|---|"]
        for s in m["segments"]:
            mean = s.get("mean_mps")
            t1 = s.get("t1")
            lines.append(
                f"| {s['target_mps']:+.2f} m/s | "
                f"{'-' if mean is None else f'{mean:+.3f} m/s'} | {s['t0']:.1f} s | "
                f"{'-' if t1 is None else f'{t1:.1f} s'} |"
            )
    lines.append("")
    for f in figures:
        lines += [f"![{f}]({f})", ""]
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", help="run folder (holds session.mcap)")


def report_main(args: argparse.Namespace) -> int:
    run = Path(args.run)
    if not (run / "session.mcap").exists():
        print(f"{run}: no session.mcap", flush=True)
        return 1
    old = {}
    if (run / "metrics.json").exists():
        old = json.loads((run / "metrics.json").read_text())
    m = write_report(
        run,
        scenario=old.get("scenario"),
        mode=old.get("mode"),  # None: the run's own record says
        wall_time_s=old.get("wall_time_s", float("nan")),
        exit_codes=old.get("exit_codes", {}),
        reason=old.get("end_reason", ""),
    )
    print(json.dumps({k: m[k] for k in ("scenario", "distance_x_m", "fell", "rtf")}))
    return 0
