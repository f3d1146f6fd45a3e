"""The whole distributed stack (launcher, 7 processes): real-time factor (also under the secure
profile and with the live view), realtime misses while walking and the realtime HMI -> motor
chain."""

from __future__ import annotations

import json
import math
import os
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import Row
from common.recording import load_by_kind
from deploy.certs import make_certs
from deploy.plan import DEFAULT_PLACEMENT
from deploy.report import write_report
from deploy.run import run_stack


def _run(
    scenario: str,
    mode: str,
    out: Path,
    placement: str = DEFAULT_PLACEMENT,
    certs: Path | None = None,
    view_port: int | None = None,
) -> dict:
    result = run_stack(
        scenario, mode, out, progress=False, timeout=600, placement=placement, certs=certs,
        view_port=view_port,
    )  # fmt: skip
    return write_report(out, scenario=scenario, mode=mode, wall_time_s=result.wall_time_s,
                        exit_codes=result.exit_codes, reason=result.reason)  # fmt: skip


def _latencies(mcap: Path) -> list[Row]:
    """Chain latencies from the recorder's receive times (one host, one monotonic clock).

    With every message recorded (record.every = 1), the recorder's receive time of each
    message is its publish time plus one hop, the same hop for all, so differences between
    messages are differences between their publish times.
    """
    by = load_by_kind(mcap)

    def times(kind: str, topic_end: str) -> dict[int, int]:
        return {m["tick"]: m["_recv_ns"] for m in by[kind] if m["_topic"].endswith(topic_end)}

    human = times("HumanState", "/human/state")
    cmd = times("MotorCommand", "/robot/command")
    state = times("RobotState", "/robot/state")
    haptic = times("HapticCommand", "/human/haptic")
    # HumanState(k) -> Reference(k) -> the controller's MotorCommand(k+1) (Reference(k-1) rule)
    h2m = [(cmd[k + 1] - t) / 1e3 for k, t in human.items() if k + 1 in cmd]
    # RobotState(k) -> the reference's HapticCommand(k+1) (it uses RobotState(k-1))
    s2h = [(haptic[k + 1] - t) / 1e3 for k, t in state.items() if k + 1 in haptic]
    rows: list[Row] = []
    for name, vals in (
        ("e2e HumanState(k) published -> MotorCommand(k+1) published", h2m),
        ("e2e RobotState(k) published -> HapticCommand(k+1) published", s2h),
    ):
        if vals:
            arr = np.asarray(vals)
            rows.append(
                {
                    "name": name,
                    "p50": float(np.percentile(arr, 50)),
                    "p99": float(np.percentile(arr, 99)),
                    "unit": "us",
                    "n": arr.size,
                    "note": "add the gateway's packet<->Zenoh figures for the UDP ends",
                }
            )
    return rows


RTF_RUNS = 5


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _host_speed_ms() -> float:
    """Best of 5 of a fixed pure-Python loop (ms): how fast this host is right now."""
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        acc: dict[int, int] = {}
        for i in range(100_000):
            acc[i % 1000] = acc.get(i % 1000, 0) + i
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


ONE_PROCESS = "one thread, no Zenoh traffic"  # deploy/closed_loop.py: every node on one thread


def _one_process_rtf(scenario: str) -> float:
    from deploy.closed_loop import run_scenario

    t0 = time.perf_counter()
    res = run_scenario(scenario)
    return float(res.trace.t[-1]) / (time.perf_counter() - t0)


def run() -> list[Row]:
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        # Latencies: every message recorded (the services read TELE_RECORD__EVERY).
        os.environ["TELE_RECORD__EVERY"] = "1"
        try:
            out = Path(tmp) / "latency"
            _run("stand", "lockstep", out)
            rows.extend(_latencies(out / "session.mcap"))
        finally:
            del os.environ["TELE_RECORD__EVERY"]
        # This VM's speed drifts by +-20 % within minutes (a fixed CPU-bound loop does too),
        # so one run says little: several, each with the host's speed measured just before.
        # Placements alternate run by run, so that a slow stretch of the host hits both;
        # the default placement again under the secure profile (docs/security.md: TLS + ACL)
        # and with the live view serving Foxglove (deploy/live_view.py, no client attached).
        certs = make_certs(Path(tmp) / "certs")
        arms = {
            DEFAULT_PLACEMENT: (DEFAULT_PLACEMENT, None, None),
            "split": ("split", None, None),
            f"{DEFAULT_PLACEMENT}, secure": (DEFAULT_PLACEMENT, certs, None),
            f"{DEFAULT_PLACEMENT}, live view": (DEFAULT_PLACEMENT, None, _free_port()),
        }
        by_placement: dict[str, list] = {label: [] for label in [*arms, ONE_PROCESS]}
        for i in range(RTF_RUNS):
            for label, runs in by_placement.items():
                host_ms = _host_speed_ms()
                if label == ONE_PROCESS:
                    runs.append((_one_process_rtf("step-in-place"), host_ms, None))
                    continue
                placement, arm_certs, view = arms[label]
                out = Path(tmp) / f"lockstep-{label.replace(', ', '-').replace(' ', '-')}{i}"
                m = _run("step-in-place", "lockstep", out, placement, arm_certs, view)
                runs.append((m["rtf"], host_ms, m))
        base = [r for r, _, _ in by_placement[DEFAULT_PLACEMENT]]
        for label in (f"{DEFAULT_PLACEMENT}, secure", f"{DEFAULT_PLACEMENT}, live view"):
            # the same round's runs are next to each other in time: compare them pair by pair
            ratios = [r / b - 1.0 for (r, _, _), b in zip(by_placement[label], base, strict=True)]
            rows.append({
                "name": f"RTF change, {label} against {DEFAULT_PLACEMENT}, pair by pair",
                "p50": 100 * float(np.median(ratios)), "p99": 100 * min(ratios), "unit": "%",
                "n": len(ratios), "target": "within 10 %" if "secure" in label else "",
                "note": "median of the pairs; p99 column = the worst pair. Pairs: "
                + ", ".join(f"{100 * x:+.1f}" for x in ratios),
            })  # fmt: skip
        for placement, runs in by_placement.items():
            rtfs = [r for r, _, _ in runs]
            rows.append({
                "name": "one-process loop real-time factor (step-in-place, deploy/closed_loop.py)"
                if placement == ONE_PROCESS
                else f"full stack lockstep real-time factor (step-in-place, {placement})",
                "p50": float(np.median(rtfs)), "p99": min(rtfs), "unit": "x", "n": len(rtfs),
                "target": ">= 1.0",
                "note": "median of runs; p99 column = the lowest run. Runs (rtf @ host loop "
                "ms): " + ", ".join(f"{r:.2f} @ {h:.0f}" for r, h, _ in runs)
                + (f"; each {runs[0][2]['sim_time_s']:.1f} s sim" if runs[0][2] else ""),
            })  # fmt: skip
        runs = by_placement[DEFAULT_PLACEMENT]
        m = sorted(runs, key=lambda r: r[0])[len(runs) // 2][2]  # the median run's metrics
        if m.get("controller_tick_ms"):
            rows.append({"name": "controller tick inside the full stack",
                         "p50": 1e3 * m["controller_tick_ms"]["p50"],
                         "p99": 1e3 * m["controller_tick_ms"]["p99"], "unit": "us",
                         "n": int(m["sim_time_s"] * 1000)})  # fmt: skip
        rows += _realtime(Path(tmp))
    return rows


def _realtime(tmp: Path) -> list[Row]:
    """Realtime, the product's mode: ticks missed while walking, and the HMI -> motor chain."""
    rows: list[Row] = []
    out = tmp / "realtime-walk"
    m = _run("velocity-tracking", "realtime", out)
    share = m.get("sim_ticks_missed_share") or 0.0
    rows.append({
        "name": f"realtime: share of sim 1 ms periods missed while walking ({DEFAULT_PLACEMENT})",
        "p50": 100.0 * share, "p99": 100.0 * share, "unit": "%",
        "n": int(m["sim_time_s"] * 1000), "target": "< 1 %",
        "note": f"walked {m['distance_x_m']:.2f} m; fell={m['fell']}; rtf {m['rtf']:.2f}",
    })  # fmt: skip
    print(json.dumps({k: m[k] for k in ("sim_time_s", "rtf", "fell", "distance_x_m")}))
    os.environ["TELE_RECORD__EVERY"] = "1"  # every message, for the chain's receive times
    try:
        out = tmp / "realtime-latency"
        _run("step-in-place", "realtime", out)
        rows.extend(_realtime_chain(out / "session.mcap"))
    finally:
        del os.environ["TELE_RECORD__EVERY"]
    return rows


def _realtime_chain(mcap: Path) -> list[Row]:
    """HumanState -> the first Reference after it -> the first MotorCommand after that, by
    the recorder's receive times (one host, one clock): the HMI sample's way to the motors
    in realtime, where nobody waits for anybody (add the gateway's packet -> HumanState)."""
    by = load_by_kind(mcap)

    def times(kind: str, topic_end: str) -> np.ndarray:
        return np.sort([m["_recv_ns"] for m in by[kind] if m["_topic"].endswith(topic_end)])

    human = times("HumanState", "/human/state")
    ref = times("Reference", "/reference")
    cmd = times("MotorCommand", "/robot/command")
    i = np.searchsorted(ref, human, side="right")
    ok = i < ref.size
    r = ref[i[ok]]
    j = np.searchsorted(cmd, r, side="right")
    ok2 = j < cmd.size
    lat = (cmd[j[ok2]] - human[ok][ok2]) / 1e3
    if lat.size == 0:
        return []
    return [{
        "name": "realtime e2e HumanState -> next Reference -> next MotorCommand",
        "p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
        "unit": "us", "n": int(lat.size),
        "note": "recorder receive times, record.every = 1 (step-in-place); add the gateway's "
        "packet -> HumanState row for the whole HMI packet -> motor command",
    }]  # fmt: skip
