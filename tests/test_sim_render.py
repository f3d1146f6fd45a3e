"""Offscreen rendering (services/sim/render.py) in a subprocess: the GL backend is chosen when
mujoco is first imported, so it cannot be switched inside this test process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _backend() -> str | None:
    import ctypes.util

    # services.sim.render.headless_gl, without importing mujoco into this process
    return "egl" if ctypes.util.find_library("EGL") else (
        "osmesa" if ctypes.util.find_library("OSMesa") else None
    )  # fmt: skip


GL = _backend()
pytestmark = pytest.mark.skipif(GL is None, reason="needs EGL or libosmesa6 (make video)")


def test_render_cli_writes_a_png_of_the_robot(tmp_path: Path) -> None:
    from PIL import Image

    out = tmp_path / "stand.png"
    env = dict(os.environ, MUJOCO_GL=GL, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.sim.render",
            "--out",
            str(out),
            "--width",
            "160",
            "--height",
            "120",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    img = np.asarray(Image.open(out))
    assert img.shape == (120, 160, 3)
    assert img.std() > 10.0  # not a blank frame


def test_render_frames_follow_the_qpos(tmp_path: Path) -> None:
    code = (
        "import numpy as np\n"
        "from services.sim.render import render_frames, render_video\n"
        "from common.robot import load_robot\n"
        "q = load_robot().stand_qpos.copy()\n"
        "q2 = q.copy(); q2[9] = -1.2; q2[14] = -1.2\n"
        "f = render_frames([q, q2], 80, 60, track=False)\n"
        "print(len(f), f[0].shape, float(np.abs(f[0].astype(int) - f[1]).mean()))\n"
        "seq = [q + (i // 100) * 0.05 * (np.arange(17) == 0) for i in range(400)]\n"
        f"render_video(seq, {str(tmp_path / 'v.mp4')!r}, fps=10, width=80, height=60, "
        "track=False)\n"
    )
    env = dict(os.environ, MUJOCO_GL=GL, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("2 (60, 80, 3)")
    assert float(proc.stdout.rsplit(" ", 1)[1]) > 0.5  # the legs moved in the picture
    import imageio_ffmpeg

    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "v.mp4"))
    assert frames == 4  # 0.4 s at 10 fps, the robot moving 5 cm a frame
