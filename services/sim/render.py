"""Offscreen rendering of recorded robot states (never inside the 1 kHz loop, DESIGN section 9).

Needs an OpenGL backend for mujoco.Renderer. Headless, with MUJOCO_GL unset and no display,
this module picks one before mujoco is imported (``headless_gl()``): EGL when libEGL is
there (Mesa's surfaceless EGL renders on the CPU with llvmpipe, no GPU needed), else OSMesa
(Debian's libosmesa6). The camera tracks the torso. Videos are H.264 MP4 through the ffmpeg
binary of the imageio-ffmpeg package.

CLI (a still of the stand keyframe, the image in common/robots/tello/README.md):
    .venv/bin/python -m services.sim.render --out common/robots/tello/stand.png
"""

from __future__ import annotations

import argparse
import ctypes.util
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np


def headless_gl() -> str | None:
    """The MUJOCO_GL backend to use without a display: egl, osmesa, or None (neither)."""
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    return None


if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    # the backend is chosen when mujoco is imported, so before it
    _gl = headless_gl()
    if _gl is not None:
        os.environ["MUJOCO_GL"] = _gl

import mujoco  # noqa: E402 - after the backend choice above

from common.robot import RobotModel, load_robot  # noqa: E402


def _camera(lookat: np.ndarray, azimuth: float, elevation: float, distance: float):
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.azimuth = azimuth
    cam.elevation = elevation
    cam.distance = distance
    return cam


def iter_frames(
    qpos_seq: Iterable[Sequence[float]],
    width: int = 320,
    height: int = 240,
    *,
    robot: RobotModel | None = None,
    azimuth: float = 135.0,
    elevation: float = -15.0,
    distance: float = 1.8,
    track: bool = True,
    shadows: bool = True,
) -> Iterator[np.ndarray]:
    """One RGB frame (height, width, 3) uint8 per qpos (17,), rendered as they are asked
    for. The camera looks at the torso. ``shadows=False`` also drops the floor's reflection:
    4x faster on a CPU renderer (what a video wants)."""
    robot = robot or load_robot()
    model = robot.model
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        lookat = None
        for qpos in qpos_seq:
            data.qpos[:] = np.asarray(qpos, dtype=float)
            mujoco.mj_kinematics(model, data)
            if lookat is None or track:
                torso = data.xpos[robot.torso_body_id]
                lookat = np.array([torso[0], torso[1], 0.4])
            renderer.update_scene(data, camera=_camera(lookat, azimuth, elevation, distance))
            if not shadows:
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            yield renderer.render().copy()
    finally:
        renderer.close()  # explicit: letting the GL context die at exit errors under osmesa


def render_frames(qpos_seq: Iterable[Sequence[float]], *args, **kwargs) -> list[np.ndarray]:
    """``iter_frames`` as a list (for a few frames: each is width x height x 3 bytes)."""
    return list(iter_frames(qpos_seq, *args, **kwargs))


def render_image(
    qpos: Sequence[float], path: str | Path, width: int = 640, height: int = 480, **kwargs
) -> Path:
    """Render one qpos to a PNG at ``path``."""
    from PIL import Image

    frame = render_frames([qpos], width, height, **kwargs)[0]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(frame).save(path)
    return path


def write_mp4(frames: Iterable[np.ndarray], path: str | Path, fps: float = 30.0) -> int:
    """Frames (all one size) to an H.264 MP4, streamed to ffmpeg; returns the frame count."""
    import imageio_ffmpeg

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = None
    n = 0
    try:
        for frame in frames:
            if writer is None:
                h, w = frame.shape[:2]
                writer = imageio_ffmpeg.write_frames(
                    str(path), (w, h), fps=fps, codec="libx264", quality=None,
                    macro_block_size=2,  # any even size (360 is not a multiple of 16)
                    ffmpeg_log_level="error", output_params=["-crf", "23", "-preset", "veryfast"],
                )  # fmt: skip
                writer.send(None)
            writer.send(np.ascontiguousarray(frame))
            n += 1
    finally:
        if writer is not None:
            writer.close()
    if n == 0:
        raise ValueError("write_mp4: no frames")
    return n


def render_video(
    qpos_seq: Sequence[Sequence[float]],
    path: str | Path,
    dt: float = 0.001,
    fps: float = 30.0,
    width: int = 640,
    height: int = 360,
    **kwargs,
) -> Path:
    """Subsample a 1 kHz qpos sequence to ``fps`` and write it as an MP4."""
    stride = max(1, round(1.0 / (fps * dt)))
    write_mp4(iter_frames(qpos_seq[::stride], width, height, **kwargs), path, fps=fps)
    return Path(path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Render a still of a Tello keyframe")
    parser.add_argument("--out", default="common/robots/tello/stand.png")
    parser.add_argument("--keyframe", default="stand")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    args = parser.parse_args(argv)
    robot = load_robot()
    path = render_image(robot.keyframe_qpos(args.keyframe), args.out, args.width, args.height)
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
