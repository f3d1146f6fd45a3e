"""The whole distributed stack (launcher, 7 processes): real-time factor and realtime misses."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from bench import Row
from common.recording import load_by_kind
from deploy.launcher import run_stack
from deploy.report import write_report


def _run(scenario: str, mode: str, out: Path) -> dict:
    result = run_stack(scenario, mode, out, progress=False, timeout=600)
    return write_report(out, scenario=scenario, mode=mode, wall_time_s=result.wall_time_s,
                        exit_codes=result.exit_codes, reason=result.reason)  # fmt: skip


def run() -> list[Row]:
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "lockstep"
        m = _run("step-in-place", "lockstep", out)
        rows.append({
            "name": "full stack lockstep real-time factor (step-in-place)",
            "p50": m["rtf"], "p99": m["rtf"], "unit": "x", "n": 1, "target": ">= 1.0",
            "note": f"{m['sim_time_s']:.1f} s sim in {m['wall_time_s']:.1f} s wall",
        })  # fmt: skip
        if m.get("controller_tick_ms"):
            rows.append({"name": "controller tick inside the full stack",
                         "p50": 1e3 * m["controller_tick_ms"]["p50"],
                         "p99": 1e3 * m["controller_tick_ms"]["p99"], "unit": "us",
                         "n": int(m["sim_time_s"] * 1000)})  # fmt: skip
        out = Path(tmp) / "realtime"
        m = _run("stand", "realtime", out)
        health = [h for h in load_by_kind(out / "session.mcap")["Health"] if h["service"] == "sim"]
        last = health[-1]["counters"] if health else {}
        ticks = max(1, int(m["sim_time_s"] * 1000))
        missed = int(last.get("overruns", 0))
        rows.append({
            "name": "realtime: share of sim ticks that missed 1 ms",
            "p50": 100.0 * missed / ticks, "p99": 100.0 * missed / ticks, "unit": "%",
            "n": ticks, "note": f"{missed} missed; fell={m['fell']}; rtf {m['rtf']:.2f}",
        })  # fmt: skip
        print(json.dumps({k: m[k] for k in ("sim_time_s", "rtf", "fell")}))
    return rows
