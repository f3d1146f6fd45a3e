"""`telelocomotion video RUN`: replay the recorded run in MuJoCo offscreen, as an MP4.

The recorded qpos (telelocomotion.load_run) is rendered at ``--fps`` (services/sim/render.py,
shadows off) with an overlay of the sim time, the robot's and the pilot's speed, the walking
phase and the haptic force sent to the pilot, and encoded to H.264 (imageio-ffmpeg's ffmpeg).
Rendering happens after the run, never in the 1 kHz loop (DESIGN section 9). Headless it needs
EGL or OSMesa (`make video` installs OSMesa when neither is there).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.config import ConfigError
from common.messages import SIDES, Phase
from telelocomotion import Run, load_run

VIDEO = "video.mp4"


@dataclass(frozen=True)
class VideoResult:
    path: Path
    frames: int
    seconds: float  # wall time to render and encode
    fps_reached: float


def _hold(table: np.ndarray | None, times: np.ndarray, field: str) -> np.ndarray | None:
    """``table[field]`` at each of ``times``: the latest row at or before it (sample and hold)."""
    if table is None:
        return None
    table = table[table["tick"] >= 0]
    if not table.size:
        return None
    i = np.clip(np.searchsorted(table["t"], times, side="right") - 1, 0, table.size - 1)
    return table[field][i]


@dataclass(frozen=True)
class Overlay:
    """The numbers written on each frame (None: not recorded)."""

    t: np.ndarray
    robot_vx: np.ndarray
    pilot_vx: np.ndarray | None
    phase: np.ndarray | None
    stance: np.ndarray | None
    force: np.ndarray | None  # (n, 2) N

    @classmethod
    def of(cls, run: Run, times: np.ndarray) -> Overlay:
        haptic = run.tables.get("human/haptic_sent")
        if haptic is None or not haptic.size:
            haptic = run.tables.get("human/haptic")
        ref = run.tables.get("reference")
        pilot_v = _hold(run.tables.get("human/state"), times, "com_vel")
        robot_v = _hold(run["robot/state"], times, "com_vel")
        assert robot_v is not None  # render_run checked the robot was recorded
        return cls(
            t=times,
            robot_vx=robot_v[:, 0],
            pilot_vx=None if pilot_v is None else pilot_v[:, 0],
            phase=_hold(ref, times, "phase"),
            stance=_hold(ref, times, "stance"),
            force=_hold(haptic, times, "force"),
        )

    def lines(self, i: int) -> list[str]:
        out = [f"t {self.t[i]:6.2f} s"]
        speeds = f"robot vx {self.robot_vx[i]:+.2f} m/s"
        if self.pilot_vx is not None:
            speeds += f"   pilot vx {self.pilot_vx[i]:+.2f} m/s"
        out.append(speeds)
        if self.phase is not None and self.stance is not None:
            phase = "SSP" if self.phase[i] == Phase.SSP else "DSP"
            out.append(f"phase {phase}, stance {SIDES[int(self.stance[i])]}")
        if self.force is not None:
            fx, fy = self.force[i]
            out.append(f"haptic Fx {fx:+5.1f} N   Fy {fy:+5.1f} N")
        return out


def _draw(frame: np.ndarray, lines: list[str], force: np.ndarray | None) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    size = max(10, frame.shape[0] // 26)
    font = ImageFont.load_default(size=size)
    pad, step = 6, size + 4
    width = max(draw.textlength(s, font=font) for s in lines) + 2 * pad
    draw.rectangle((0, 0, width, pad + step * len(lines) + 2), fill=(0, 0, 0, 150))
    for k, s in enumerate(lines):
        draw.text((pad, pad + k * step), s, fill=(255, 255, 255, 255), font=font)
    if force is not None:  # the haptic force as an arrow, 3 px per N, bottom left
        cx, cy = 60, frame.shape[0] - 60
        # sagittal force to the right, frontal (y left) up, as seen from behind the pilot
        tip = (cx + 3 * force[0], cy - 3 * force[1])
        draw.ellipse((cx - 45, cy - 45, cx + 45, cy + 45), outline=(255, 255, 255, 120))
        draw.line((cx, cy, *tip), fill=(255, 160, 30, 255), width=3)
        draw.ellipse((tip[0] - 4, tip[1] - 4, tip[0] + 4, tip[1] + 4), fill=(255, 160, 30, 255))
    return np.asarray(img)


def render_run(
    run_dir: Path, fps: float = 30.0, width: int = 640, height: int = 360, max_seconds: float = 0.0
) -> VideoResult:
    from services.sim.render import iter_frames, write_mp4

    run = load_run(run_dir)
    robot = run.tables.get("robot/state")
    robot = None if robot is None else robot[robot["tick"] >= 0]
    if robot is None or not robot.size:
        raise ConfigError(f"{run_dir}/session.mcap has no RobotState")
    t0, t1 = float(robot["t"][0]), float(robot["t"][-1])
    if max_seconds > 0:
        t1 = min(t1, t0 + max_seconds)
    times = np.arange(t0, t1 + 1e-9, 1.0 / fps)
    qpos = _hold(robot, times, "qpos")
    overlay = Overlay.of(run, times)

    def frames() -> Iterator[np.ndarray]:
        for i, frame in enumerate(iter_frames(qpos, width, height, shadows=False)):
            force = None if overlay.force is None else overlay.force[i]
            yield _draw(frame, overlay.lines(i), force)

    start = time.perf_counter()
    n = write_mp4(frames(), Path(run_dir) / VIDEO, fps=fps)
    seconds = time.perf_counter() - start
    result = VideoResult(Path(run_dir) / VIDEO, n, seconds, n / max(seconds, 1e-9))
    print(f"video: {result.path} ({n} frames, {width}x{height}, {result.fps_reached:.1f} frames/s)")
    return result


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", help="run folder with session.mcap")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--max-seconds", type=float, default=0.0, help="only the first N s (0: all)")


def video_main(args: argparse.Namespace) -> int:
    if args.fps <= 0 or args.width < 16 or args.height < 16 or args.width % 2 or args.height % 2:
        raise ConfigError("--fps must be > 0, --width and --height even and at least 16")
    render_run(Path(args.run), args.fps, args.width, args.height, args.max_seconds)
    return 0
