"""The run's figures of merit, from its recording and its events (metrics.json's numbers).

The report (deploy/report.py) writes them; the matrix (deploy/matrix.py) reuses the
touchdown sync and the overshoot past a stop.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.config import ServiceConfig
from telelocomotion.runs import Run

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
    m["stop_overshoot_m"] = stop_overshoot(m["segments"], robot)
    m["dcm_error_rms"] = _dcm_errors(robot, ref, h_r, w_r)
    m["touchdown_sync_ms"] = touchdown_sync(events)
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
    m["human_side_missed_share"] = {
        name: share
        for name in ("reference", "pilot")
        if (share := _periods_missed(tables.get(f"health/{name}"))) is not None
    }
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


def stop_overshoot(segments: list[dict[str, Any]], robot: Series | None) -> float | None:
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


def error_parts(robot: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """A tracking error split into the part a gain on the reference explains and the rest.

    With robot = g ref + n (g by least squares on the de-meaned signals, n uncorrelated
    with ref): err^2 = mean^2 + (g - 1)^2 var(ref) + var(n). For the frontal DCM, g is how
    much farther than the scaled pilot the robot swings, and n its motion off that shape
    (docs/reference.md, "The frontal error")."""
    r, d = np.asarray(robot, float), np.asarray(ref, float)
    rc, dc = r - r.mean(), d - d.mean()
    gain = float(np.dot(rc, dc) / np.dot(dc, dc))
    return {
        "rms": float(np.sqrt(np.mean((r - d) ** 2))),
        "mean": float(np.mean(r - d)),
        "gain": gain,
        "correlation": float(np.corrcoef(rc, dc)[0, 1]),
        "amplitude_rms": abs(gain - 1.0) * float(dc.std()),
        "residual_rms": float((rc - gain * dc).std()),
    }


def touchdown_sync(events: list[dict[str, Any]]) -> dict[str, float]:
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


def _periods_missed(health: np.ndarray | None) -> float | None:
    """Realtime: the share of a paced loop's 1 ms periods it missed between its first and
    its last Health (the reference steps them on return, ``realtime.max_catch_up_ticks``;
    the pilot's body lives them; the UDP packets of those periods are not sent); None in
    lockstep or with fewer than two Health messages."""
    if health is None or len(health) < 2:
        return None
    first, last = health[0], health[-1]
    span = float(last["t"] - first["t"])
    if span <= 0.0:
        return None
    missed = last["counters"].get("overruns", 0) - first["counters"].get("overruns", 0)
    return min(1.0, max(0.0, float(missed)) * DT / span)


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


def rtf(states: np.ndarray | None) -> float:
    """Sim time over wall time while the robot ran (from the recorder's receive times)."""
    if states is None or len(states) < 2:
        return float("nan")
    ticks, times = states["tick"].tolist(), states["recv_ns"].tolist()
    return (ticks[-1] - ticks[0]) * DT / max((times[-1] - times[0]) * 1e-9, 1e-9)
