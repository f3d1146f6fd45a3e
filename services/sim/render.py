"""Offscreen rendering of recorded robot states (never inside the 1 kHz loop, DESIGN section 9).

Needs an OpenGL backend for mujoco.Renderer: on a headless Debian machine
``apt-get install -y libosmesa6`` and ``MUJOCO_GL=osmesa`` (set here if MUJOCO_GL is unset and
no display exists, before mujoco creates a context). The camera tracks the torso.

CLI (a still of the stand keyframe, the image in common/robots/tello/README.md):
    MUJOCO_GL=osmesa .venv/bin/python -m services.sim.render --out common/robots/tello/stand.png
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    # the backend is chosen when mujoco is imported; osmesa is the one that works headless here
    os.environ["MUJOCO_GL"] = "osmesa"

import mujoco

from common.robot import RobotModel, load_robot


def _camera(lookat: np.ndarray, azimuth: float, elevation: float, distance: float):
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.azimuth = azimuth
    cam.elevation = elevation
    cam.distance = distance
    return cam


def render_frames(
    qpos_seq: Iterable[Sequence[float]],
    width: int = 320,
    height: int = 240,
    *,
    robot: RobotModel | None = None,
    azimuth: float = 135.0,
    elevation: float = -15.0,
    distance: float = 1.8,
    track: bool = True,
) -> list[np.ndarray]:
    """One RGB frame (height, width, 3) uint8 per qpos (17,). The camera looks at the torso."""
    robot = robot or load_robot()
    model = robot.model
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=height, width=width)
    frames: list[np.ndarray] = []
    try:
        lookat = None
        for qpos in qpos_seq:
            data.qpos[:] = np.asarray(qpos, dtype=float)
            mujoco.mj_kinematics(model, data)
            if lookat is None or track:
                torso = data.xpos[robot.torso_body_id]
                lookat = np.array([torso[0], torso[1], 0.4])
            renderer.update_scene(data, camera=_camera(lookat, azimuth, elevation, distance))
            frames.append(renderer.render().copy())
    finally:
        renderer.close()  # explicit: letting the GL context die at exit errors under osmesa
    return frames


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


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 15.0) -> Path:
    """Frames to an animated GIF (Pillow; no ffmpeg on this machine)."""
    from PIL import Image

    if not frames:
        raise ValueError("write_gif: no frames")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
    )
    return path


def render_video(
    qpos_seq: Sequence[Sequence[float]],
    path: str | Path,
    dt: float = 0.001,
    fps: float = 15.0,
    width: int = 320,
    height: int = 240,
    **kwargs,
) -> Path:
    """Subsample a 1 kHz qpos sequence to ``fps`` and write it as a GIF."""
    stride = max(1, round(1.0 / (fps * dt)))
    frames = render_frames(qpos_seq[::stride], width, height, **kwargs)
    return write_gif(frames, path, fps=fps)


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
