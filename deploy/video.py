"""`telelocomotion video RUN`: replay the recorded qpos into MuJoCo and render a GIF offscreen.

Rendering happens after the run, never in the 1 kHz loop (DESIGN section 9). Headless it
needs Debian's libosmesa6 and MUJOCO_GL=osmesa (`make video` installs and sets both).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from common.recording import read_records


def recorded_qpos(run: Path) -> tuple[np.ndarray, np.ndarray]:
    ticks, qpos = [], []
    for rec in read_records(run / "session.mcap"):
        if rec.kind == "RobotState" and rec.data.get("tick", -1) >= 0:
            ticks.append(rec.data["tick"])
            qpos.append(rec.data["qpos"])
    order = np.argsort(ticks)
    return np.asarray(ticks)[order], np.asarray(qpos, dtype=float)[order]


def render_run(
    run: Path, fps: float = 15.0, width: int = 320, height: int = 240, max_seconds: float = 0.0
) -> Path:
    from services.sim.render import render_frames, write_gif

    ticks, qpos = recorded_qpos(run)
    if ticks.size == 0:
        raise ValueError(f"{run}/session.mcap has no RobotState")
    wanted = np.arange(ticks[0], ticks[-1] + 1, round(1000.0 / fps))
    if max_seconds > 0:
        wanted = wanted[: int(max_seconds * fps)]
    idx = np.clip(np.searchsorted(ticks, wanted), 0, ticks.size - 1)
    frames = render_frames(qpos[idx], width, height)
    out = write_gif(frames, run / "video.gif", fps=fps)
    print(f"video: {out} ({len(frames)} frames)")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", help="run folder with session.mcap")
    p.add_argument("--fps", type=float, default=15.0)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--max-seconds", type=float, default=0.0, help="only the first N s (0: all)")


def video_main(args: argparse.Namespace) -> int:
    render_run(Path(args.run), args.fps, args.width, args.height, args.max_seconds)
    return 0
