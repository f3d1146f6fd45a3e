"""The run report: metrics.json (deploy/metrics.py), figures (the paper's Fig. 6-8,
deploy/figures.py) and report.md from a run folder.

`telelocomotion report RUN` rewrites it from RUN/session.mcap and RUN/events.json.
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from common.config import ServiceConfig
from deploy.figures import write_figures
from deploy.metrics import compute_metrics, rtf
from telelocomotion.runs import SESSION, Run, load_run


def _events(run: Path, recorded: list[dict[str, Any]]) -> list[dict[str, Any]]:
    path = run / "events.json"
    if path.exists():
        events = json.loads(path.read_text())
        if events:
            return events
    return recorded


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
        "rtf": rtf(recording.tables.get("robot/state")),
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


def _m_or_dash(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} m"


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
        if m.get("human_side_missed_share"):
            shares = ", ".join(
                f"{name} {100 * v:.1f} %" for name, v in m["human_side_missed_share"].items()
            )
            lines.append(f"| human side 1 ms periods missed (realtime) | {shares} |")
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
