"""`telelocomotion matrix`: N seeded pilots x scenarios, one run each, a table of outcomes.

Pilot i is ``services.pilot.variety.draw_pilot(i)`` (seeds 0..N-1, so a matrix repeats), run
on each scenario with the overrides that realise it (``PilotDraw.overrides()``: the pilot's
body, gait and seed; the reference gets the height and mass an operator would type in).

Modes (``--mode``):
- ``lockstep``: the one-process closed loop (deploy/closed_loop.run_scenario, every core in
  the lockstep order, no Zenoh), one run per worker process (``--jobs``, one per core);
- ``realtime``: the whole distributed stack (deploy/run.run_stack, every service its own
  process, paced by the wall clock), one run at a time; each run folder is kept under
  ``<out>/<scenario>-pilot<seed>/`` with its report.

Writes ``<out>/matrix.json`` (every figure, per run) and ``<out>/matrix.md`` (the table).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

DEFAULT_SCENARIOS = "velocity-tracking,backward,stop,long-dsp"
MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class Task:
    seed: int  # the pilot (draw_pilot(seed))
    scenario: str
    mode: str = "lockstep"
    max_s: float | None = None  # cap on simulated time (None: the scenario's own)
    stand_after_s: float = 0.5
    out: str = ""  # run folder (realtime)
    placement: str = "sides"  # realtime: which services share a process (deploy/placement.py)
    sets: tuple[str, ...] = ()  # SERVICE.KEY=VALUE for every run, after the pilot's own


# ----------------------------------------------------------------------------------------
# One run
# ----------------------------------------------------------------------------------------
def _walked(x: Any, every: int = 100) -> float:
    """Path length of the robot CoM x, sampled every ``every`` ticks (sway averages out)."""
    import numpy as np

    xs = np.asarray(x)[::every]
    return float(np.sum(np.abs(np.diff(xs)))) if xs.size > 1 else 0.0


def pilot_dsps(events: Sequence[dict[str, Any]], dt: float) -> list[tuple[float, float]]:
    """The pilot's double supports as the reference detected them: (start, end) [s], from
    each touchdown to the next lift-off (the reference's touchdown / step_start events)."""
    out: list[tuple[float, float]] = []
    start: float | None = 0.0  # the pilot starts on both feet
    for e in events:
        if e["source"] != "reference":
            continue
        if e["kind"] == "touchdown":
            start = e["tick"] * dt
        elif e["kind"] == "step_start" and start is not None:
            out.append((start, e["tick"] * dt))
            start = None
    return out


def stop_overshoot(target: Any, t: Any, x: Any) -> float | None:
    """How far the robot went past the target's last stop [m], in the direction the target
    was moving, after it stopped (None: the target never moves or the run ended before).
    ``target``: services.pilot.scenario.TargetTrajectory; ``t``, ``x``: per tick (CoM x
    relative to the start; the pilot places the target on the robot's first tick)."""
    from deploy.metrics import past_stop

    moving = [i for i, seg in enumerate(target.scenario.segments) if seg.speed != 0.0]
    if not moving:
        return None
    last = moving[-1]
    t_stop = target.starts[last + 1][0] if last + 1 < len(target.starts) else target.end_t
    speed = target.scenario.segments[last].speed
    return past_stop(t, x, t_stop, target.at(t_stop)[0], speed)


def split_sets(sets: Sequence[str]) -> list[tuple[str, str]]:
    """``SERVICE.KEY=VALUE`` -> (SERVICE, ``KEY=VALUE``), as ``run --set`` checks them
    (deploy.settings.parse_set: SettingsError, a ValueError, naming a bad one); ``all.``
    becomes one setting per service of the one-process loop."""
    from deploy.closed_loop import SERVICES
    from deploy.settings import ALL, parse_set

    out = []
    for item in sets:
        svc, setting = parse_set(item)
        out += [(name, setting) for name in SERVICES] if svc == ALL else [(svc, setting)]
    return out


def run_lockstep(task: Task) -> dict[str, Any]:
    """One pilot x scenario in the one-process closed loop: the row of the table."""
    import numpy as np

    from common.config import load
    from deploy.closed_loop import dcm_error_rms, run_scenario
    from deploy.metrics import touchdown_sync
    from services.pilot.scenario import TargetTrajectory, load_scenario
    from services.pilot.variety import draw_pilot
    from services.reference.config import ReferenceConfig

    draw = draw_pilot(task.seed)
    overrides = draw.overrides()
    for svc, setting in split_sets(task.sets):
        overrides.setdefault(svc, []).append(setting)
    t0 = time.perf_counter()
    res = run_scenario(
        task.scenario,
        stand_after_s=task.stand_after_s,
        max_s=task.max_s,
        overrides=overrides,
    )
    wall = time.perf_counter() - t0
    rcfg = load(ReferenceConfig, env={})
    com_x = np.asarray(res.trace.robot_com)[:, 0] - res.x0
    sag, front = dcm_error_rms(res, rcfg.omega_robot, rcfg.robot_model.lip_height)
    sync = touchdown_sync(res.events)
    dsps = pilot_dsps(res.events, res.dt)[1:]  # not the first, standing one
    end_t = res.fall_t if res.fell else len(res.trace.t) * res.dt
    before = [d for d in dsps if d[1] <= end_t]
    longest = max(before, key=lambda d: d[1] - d[0], default=None)
    target = TargetTrajectory(load_scenario(task.scenario))
    return {
        "seed": task.seed,
        "scenario": task.scenario,
        "mode": task.mode,
        "pilot": draw.summary(),
        "fell": res.fell,
        "fall_t": res.fall_t,
        "fall_reason": res.fall_reason,
        "done": res.done_t is not None,
        "sim_s": len(res.trace.t) * res.dt,
        "wall_s": wall,
        "x_end_m": res.final_x,
        "walked_m": _walked(com_x),
        "target_end_m": target.end_x,
        "stop_overshoot_m": stop_overshoot(target, np.asarray(res.trace.t), com_x),
        "touchdown_sync_ms": sync,
        "dcm_err_rms": {"sagittal": sag, "frontal": front},
        # the pilot's longest DSP (after the first) before the end or the fall: (start, end) s
        "pilot_dsp_longest": list(longest) if longest else None,
        "pilot_dsp_last": list(before[-1]) if before else None,
        "robot_touchdowns": sum(
            1 for e in res.events if e["kind"] == "touchdown" and e["source"] == "controller"
        ),
        "error": "",
    }


def run_realtime(task: Task) -> dict[str, Any]:
    """One pilot x scenario with the whole distributed stack in realtime (the launcher's
    run_stack, every service its own process), the pilot's overrides as ``--set``s; the
    row from the run's metrics.json (the report's own figures)."""
    from deploy.report import write_report
    from deploy.run import run_stack
    from services.pilot.scenario import TargetTrajectory, load_scenario
    from services.pilot.variety import draw_pilot

    draw = draw_pilot(task.seed)
    sets = [f"{svc}.{o}" for svc, ovs in draw.overrides().items() for o in ovs]
    sets += task.sets
    out = Path(task.out or "runs/matrix") / f"{Path(task.scenario).stem}-pilot{task.seed}"
    t0 = time.perf_counter()
    res = run_stack(
        task.scenario, "realtime", out, progress=False, sets=sets, placement=task.placement
    )
    wall = time.perf_counter() - t0
    m = write_report(
        out,
        scenario=task.scenario,
        mode="realtime",
        wall_time_s=res.wall_time_s,
        exit_codes=res.exit_codes,
        reason=res.reason,
        cpu_s=res.cpu_s,
    )
    falls = [e for e in res.events if e["kind"] == "fall"]
    done = any(e["kind"] == "scenario" and e["payload"].get("state") == "done" for e in res.events)
    return {
        "seed": task.seed,
        "scenario": task.scenario,
        "mode": task.mode,
        "pilot": draw.summary(),
        "fell": bool(m.get("fell")),
        "fall_t": falls[0]["tick"] * 1e-3 if falls else None,
        "fall_reason": str(falls[0]["payload"].get("reason", "")) if falls else "",
        "done": done,
        "sim_s": m.get("sim_time_s", 0.0),
        "wall_s": wall,
        "x_end_m": m.get("final_x_m", 0.0),
        "walked_m": m.get("max_forward_m", 0.0) + m.get("max_backward_m", 0.0),
        "target_end_m": TargetTrajectory(load_scenario(task.scenario)).end_x,
        "stop_overshoot_m": m.get("stop_overshoot_m"),
        "touchdown_sync_ms": m.get("touchdown_sync_ms", {}),
        "dcm_err_rms": m.get("dcm_error_rms", {}),
        "ticks_missed_share": m.get("sim_ticks_missed_share"),
        "pilot_dsp_longest": None,
        "pilot_dsp_last": None,
        "robot_touchdowns": sum(
            1 for e in res.events if e["kind"] == "touchdown" and e["source"] == "controller"
        ),
        "error": "" if res.ok or m.get("fell") else res.reason,
    }


RUNNERS: dict[str, Callable[[Task], dict[str, Any]]] = {
    "lockstep": run_lockstep,
    "realtime": run_realtime,
}


def run_task(task: Task) -> dict[str, Any]:
    """A worker's call: the row, or a row carrying the error (one bad run spoils no matrix)."""
    try:
        return RUNNERS[task.mode](task)
    except NotImplementedError:
        raise
    except Exception as exc:  # reported in the table
        from services.pilot.variety import draw_pilot

        return {
            "seed": task.seed,
            "scenario": task.scenario,
            "mode": task.mode,
            "pilot": draw_pilot(task.seed).summary(),
            "error": f"{type(exc).__name__}: {exc}",
        }


# ----------------------------------------------------------------------------------------
# The matrix
# ----------------------------------------------------------------------------------------
def run_matrix(
    pilots: int,
    scenarios: Sequence[str],
    mode: str = "lockstep",
    jobs: int = 2,
    max_s: float | None = None,
    stand_after_s: float = 0.5,
    out: Path | None = None,
    progress: Callable[[dict[str, Any], int, int], None] | None = None,
    placement: str = "sides",
    sets: Sequence[str] = (),
    first_pilot: int = 0,
) -> list[dict[str, Any]]:
    """Every pilot (seeds first_pilot..first_pilot+pilots-1) x every scenario; rows sorted
    by seed, then scenario. ``sets``: SERVICE.KEY=VALUE settings for every run (after the
    pilot's own)."""
    if mode not in RUNNERS:
        raise ValueError(f"mode {mode!r}; allowed: {', '.join(MODES)}")
    if pilots < 1 or not scenarios:
        raise ValueError("need at least one pilot and one scenario")
    if first_pilot < 0:
        raise ValueError(f"--first-pilot {first_pilot}: a pilot seed is an integer >= 0")
    from services.pilot.scenario import load_scenario

    for name in scenarios:
        load_scenario(name)  # a bad name fails before any run (ConfigError)
    split_sets(sets)  # ValueError before any run
    order = {name: i for i, name in enumerate(scenarios)}
    tasks = [
        Task(seed, name, mode, max_s, stand_after_s, str(out or ""), placement, tuple(sets))
        for seed in range(first_pilot, first_pilot + pilots)
        for name in scenarios
    ]
    if mode == "realtime":
        jobs = 1  # the whole stack takes both cores (and realtime is judged alone)
    rows: list[dict[str, Any]] = []
    if jobs <= 1:
        for task in tasks:
            rows.append(run_task(task))
            if progress:
                progress(rows[-1], len(rows), len(tasks))
    else:
        # spawn: each worker imports MuJoCo and the cores afresh (nothing shared by fork)
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(processes=min(jobs, len(tasks))) as pool:
            for row in pool.imap_unordered(run_task, tasks):
                rows.append(row)
                if progress:
                    progress(row, len(rows), len(tasks))
    rows.sort(key=lambda r: (r["seed"], order[r["scenario"]]))
    return rows


# ----------------------------------------------------------------------------------------
# The table
# ----------------------------------------------------------------------------------------
def _f(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, fmt)


def table_row(r: dict[str, Any]) -> list[str]:
    p = r["pilot"]
    lo, hi = p["swing_height"]
    head = [
        str(r["seed"]),
        _f(p["lip_height"], ".3f"),
        _f(p["mass"], ".1f"),
        _f(p["t_ssp"], ".3f"),
        _f(p["t_dsp"], ".3f"),
        f"{lo * 100:.1f}-{hi * 100:.1f}",
        _f(p["foot_width"], ".3f"),
        r["scenario"],
    ]
    if r.get("error"):
        return [*head, f"error: {r['error']}", *[""] * (len(COLUMNS) - len(head) - 1)]
    fell = f"yes, {r['fall_t']:.2f} s" if r["fell"] else ("no" if r["done"] else "no (cut)")
    longest = r.get("pilot_dsp_longest")
    dsp = f"{longest[1] - longest[0]:.2f} @ {longest[0]:.1f}" if longest else "-"
    sync = r["touchdown_sync_ms"]
    dcm = r["dcm_err_rms"]
    return [
        *head,
        fell,
        _f(r["walked_m"], ".2f"),
        f"{_f(r['x_end_m'], '.2f')} / {_f(r['target_end_m'], '.2f')}",
        _f(r.get("stop_overshoot_m"), ".2f"),
        f"{_f(sync.get('p50'), '.0f')} ({sync.get('n', 0)})",
        f"{_f(dcm['sagittal'], '.3f')} / {_f(dcm['frontal'], '.3f')}",
        dsp,
        _f(r["sim_s"], ".1f"),
    ]


COLUMNS = [
    "seed",
    "h_H [m]",
    "m_H [kg]",
    "T_SSP [s]",
    "T_DSP [s]",
    "swing [cm]",
    "width [m]",
    "scenario",
    "fell?",
    "walked [m]",
    "x end / target [m]",
    "stop overshoot [m]",
    "touchdown sync p50 [ms] (n)",
    "DCM err RMS sag / front",
    "longest pilot DSP [s] @ t",
    "sim [s]",
]


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(table_row(r)) + " |" for r in rows]
    ok = [r for r in rows if not r.get("error")]
    fell = [r for r in ok if r["fell"]]
    lines += [
        "",
        f"{len(fell)} of {len(ok)} runs fell"
        + (f"; {len(rows) - len(ok)} runs failed to run" if len(ok) < len(rows) else "")
        + ". Walked: path length of the robot CoM x (0.1 s samples); x end: where the robot"
        " ended (or fell) from its start, target: where the scenario's target ends."
        " Touchdown sync: |robot - pilot| touchdown time, same foot, p50 (count)."
        " DCM error: robot vs its Reference, normalised by h_R. Longest pilot DSP: the"
        " longest double support the reference detected (after the first) before the end"
        " or the fall, and when it began.",
    ]
    return "\n".join(lines) + "\n"


def write(rows: Sequence[dict[str, Any]], out: Path, meta: dict[str, Any]) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / "matrix.json", out / "matrix.md"
    from deploy.report import _json_clean  # NaN -> null: strict JSON

    data = _json_clean({"meta": meta, "rows": [dict(r) for r in rows]})
    js.write_text(json.dumps(data, indent=1, allow_nan=False, default=str) + "\n")
    first = meta.get("first_pilot", 0)
    seeds = f" (seeds {first}-{first + meta['pilots'] - 1})" if first else ""
    title = (
        f"# Pilot matrix ({meta['mode']}): {meta['pilots']} pilots{seeds} x "
        f"{', '.join(meta['scenarios'])}\n\n"
    )
    md.write_text(title + markdown(rows))
    return js, md


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pilots", type=int, default=24, help="pilots drawn with seeds 0..N-1")
    p.add_argument(
        "--first-pilot", type=int, default=0, metavar="SEED",
        help="start the seeds here (SEED..SEED+N-1): the defaults were tuned on 0..23, "
        "so 24 and on are pilots they have never seen",
    )  # fmt: skip
    p.add_argument(
        "--scenarios", default=DEFAULT_SCENARIOS, help="comma-separated scenario names or files"
    )
    p.add_argument("--mode", choices=MODES, default="lockstep", help="lockstep: one process")
    p.add_argument("--jobs", type=int, default=2, help="runs in parallel (one per core)")
    p.add_argument("--max-s", type=float, default=None, help="cap on each run's sim time [s]")
    p.add_argument("--stand-after", type=float, default=0.5, help="run on after the end [s]")
    p.add_argument("--out", default="runs/matrix", help="folder for matrix.json / matrix.md")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    from deploy.launcher import add_set_argument
    from deploy.placement import PLACEMENTS
    from deploy.plan import DEFAULT_PLACEMENT

    p.add_argument(
        "--placement",
        default=DEFAULT_PLACEMENT,
        choices=sorted(PLACEMENTS),
        help=f"realtime: which services share a process (default {DEFAULT_PLACEMENT})",
    )
    add_set_argument(
        p,
        "a setting of one service for every run (repeatable), e.g. "
        "reference.foothold.dsp_model=constant_velocity",
    )
    p.add_argument(
        "--config",
        dest="config_file",
        metavar="FILE.toml",
        help="settings file for every run, as `run --config` takes it (before the --set "
        "options), e.g. deploy/profiles/land-with-pilot.toml",
    )


def main(args: argparse.Namespace) -> int:
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    out = Path(args.out)
    t0 = time.monotonic()

    def progress(row: dict[str, Any], i: int, n: int) -> None:
        if args.quiet:
            return
        what = row.get("error") or (
            f"fell at {row['fall_t']:.2f} s" if row["fell"] else f"x end {row['x_end_m']:.2f} m"
        )
        print(
            f"[{i}/{n} {time.monotonic() - t0:.0f} s] pilot {row['seed']} "
            f"{row['scenario']}: {what}",
            file=sys.stderr,
            flush=True,
        )

    from common.config import ConfigError
    from deploy.settings import SettingsError, collect

    try:
        sets = [f"{svc}.{setting}" for svc, setting in collect(args.sets, args.config_file)]
    except SettingsError as exc:
        print(f"telelocomotion matrix: {exc}", file=sys.stderr)
        return 2
    try:
        rows = run_matrix(
            args.pilots,
            scenarios,
            args.mode,
            args.jobs,
            args.max_s,
            args.stand_after,
            out,
            progress,
            args.placement,
            sets,
            args.first_pilot,
        )
    except NotImplementedError as exc:
        print(exc, file=sys.stderr)
        return 2
    except (ConfigError, ValueError) as exc:
        print(f"telelocomotion matrix: {exc}", file=sys.stderr)
        return 2
    meta = {
        "mode": args.mode,
        "pilots": args.pilots,
        "first_pilot": args.first_pilot,
        "scenarios": scenarios,
        "jobs": args.jobs,
        "placement": args.placement if args.mode == "realtime" else "one process",
        "max_s": args.max_s,
        "stand_after_s": args.stand_after,
        "config_file": args.config_file,
        "sets": sets,
        "wall_s": time.monotonic() - t0,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    js, md = write(rows, out, meta)
    print(markdown(rows))
    print(f"wrote {md} and {js}")
    return 1 if any(r.get("error") for r in rows) else 0
