"""Recordings a lab can look at: Foxglove frames, scene, plots, attachments, metadata (issue 18).

Read back with the mcap reader and the protobuf schemas the file carries, as Foxglove does.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.config import ServiceConfig
from common.foxglove_view import FoxgloveView
from common.keys import Keys
from common.kinematics import Kinematics
from common.messages import RobotState
from common.robot import ROBOT_DIR, load_robot
from services.recorder.writer import SessionWriter
from tests.mcap_read import Mcap, read_mcap
from tests.scenarios import short_step_in_place

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]


def _state(tick: int, rng: np.random.Generator) -> RobotState:
    robot = load_robot()
    qpos = robot.stand_qpos.copy()
    qpos[:3] += rng.normal(0, 0.05, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[7:] += rng.normal(0, 0.1, 10)
    force = np.array([[2.0, 1.0, 40.0], [0.0, 0.0, 0.0], [-3.0, 0.5, 35.0], [0.0, 0.0, 60.0]])
    return RobotState(
        tick=tick, t=tick * 1e-3, qpos=qpos, contact_force=force, com_pos=[0.1, 0.0, 0.6],
        com_vel=[0.3, 0.05, 0.0], foot_pos=[[0.0, 0.1, 0.03], [0.05, -0.1, 0.0]],
        foot_quat=[[1.0, 0.0, 0.0, 0.0]] * 2,
    )  # fmt: skip


def _torso(tf) -> tuple[np.ndarray, np.ndarray]:
    (torso,) = [t for t in tf.transforms if t.child_frame_id == "torso"]
    assert torso.parent_frame_id == "world"
    r, q = torso.translation, torso.rotation
    return np.array([r.x, r.y, r.z]), np.array([q.w, q.x, q.y, q.z])


def test_body_frames_compose_to_mujocos_world_poses() -> None:
    robot = load_robot()
    kin = Kinematics(robot)
    qpos = _state(0, np.random.default_rng(1)).qpos
    poses = kin.poses(qpos)
    assert len(kin.names) == robot.model.nbody - 1
    world = {"world": (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))}
    import mujoco

    for i, (name, parent) in enumerate(zip(kin.names, kin.parents, strict=True)):
        pp, pq = world[parent]
        pos, quat = np.empty(3), np.empty(4)
        mujoco.mju_mulPose(pos, quat, pp, pq, poses.local_pos[i], poses.local_quat[i])
        world[name] = (pos, quat)
        assert np.allclose(pos, poses.world_pos[i], atol=1e-12), name
        assert np.allclose(np.abs(quat @ poses.world_quat[i]), 1.0, atol=1e-12), name
    assert np.allclose(world["torso"][0], qpos[:3]) and np.allclose(world["torso"][1], qpos[3:7])


def test_flat_fields_are_named_and_complete() -> None:
    view = FoxgloveView(Keys(), load_robot(), ServiceConfig().omega_robot)
    st = _state(3, np.random.default_rng(2))
    flat = view.flat(st)
    assert flat["left_foot_z"] == 0.03 and flat["right_foot_x"] == 0.05
    assert flat["left_knee"] == st.qpos[load_robot().qpos_idx[3]]
    assert flat["base_qw"] == st.qpos[3] and flat["right_heel_fz"] == 60.0
    assert flat["tau_right_m5"] == 0.0 and flat["com_vx"] == 0.3
    assert flat["dcm_x"] == pytest.approx(0.1 + 0.3 / ServiceConfig().omega_robot)
    arrays = 17 + 16 + 10 + 12 + 3 + 3 + 6 + 8
    assert len(flat) == 4 + arrays + 2  # seq, tick, t, fallen; every element; dcm
    from common.flat_fields import flat_layout
    from common.foxglove_view import FLAT_KINDS
    from common.messages import BY_KIND

    for kind in FLAT_KINDS:  # no two elements share a name (a dict would merge them)
        names = flat_layout(BY_KIND[kind], load_robot().model).names()
        assert len(names) == len(set(names)), kind


def test_session_writer_frames_scene_attachments_and_decimation(tmp_path) -> None:
    cfg = ServiceConfig()
    keys = Keys(cfg.robot)
    (tmp_path / "run.json").write_text(json.dumps({"git_commit": "abc", "seeds": {"sim": 7}}))
    out = io.BytesIO()
    writer = SessionWriter(out, cfg, run_folder=tmp_path, scene_hz=100.0)
    rng = np.random.default_rng(3)
    states = [_state(k, rng) for k in range(1, 41)]
    for st in states:
        writer.write(keys.rec(keys.robot_state), st.to_bytes())
    writer.finish()
    path = tmp_path / "s.mcap"
    path.write_bytes(out.getvalue())
    rec = read_mcap(path)
    tfs = rec.messages["/tf"]
    assert [log for log, _ in tfs] == [1_000_000, 11_000_000, 21_000_000, 31_000_000]  # 100 Hz
    by_log = {int(st.t * 1e9): st for st in states}
    for log, tf in tfs:
        pos, quat = _torso(tf)
        np.testing.assert_allclose(pos, by_log[log].qpos[:3], atol=1e-6)
        np.testing.assert_allclose(quat, by_log[log].qpos[3:7], atol=1e-6)
    assert len(rec.messages["/plot/robot/state"]) == 40  # plots at the recorded rate
    assert rec.metadata["run"] == {"git_commit": "abc", "seeds": '{"sim": 7}'}
    assert rec.attachments["tello.xml"] == (ROBOT_DIR / "tello.xml").read_bytes()
    _, scene = rec.messages["/scene"][0]
    ids = {e.id for e in scene.entities}
    assert {"feet", "com", "dcm", "contact_forces", "support_polygon"} <= ids
    (forces,) = [e for e in scene.entities if e.id == "contact_forces"]
    assert len(forces.arrows) == 3  # the unloaded left heel has none
    (polygon,) = [e for e in scene.entities if e.id == "support_polygon"]
    assert len(polygon.lines[0].points) == 3


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> Path:
    """A real 2 s lockstep run of every service (deploy.cli run)."""
    tmp = tmp_path_factory.mktemp("lab")
    scenario = short_step_in_place(tmp, 2.0)
    out = tmp / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "deploy.cli", "run", "--quiet", "--scenario", str(scenario),
           "--out", str(out)]  # fmt: skip
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=280)
    assert p.returncode == 0, p.stdout + p.stderr
    return out


@pytest.fixture(scope="module")
def recording(short_run) -> Mcap:
    return read_mcap(short_run / "session.mcap")


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_recorded_run_has_frames_that_match_robot_state(recording) -> None:
    states = {log: s for log, s in recording.messages["tele/tello/robot/state"] if s["tick"] >= 0}
    assert recording.encodings["/tf"] == ("protobuf", "foxglove.FrameTransforms")
    tfs = recording.messages["/tf"]
    assert len(tfs) > 100
    nbody = load_robot().model.nbody - 1
    for log, tf in tfs:
        assert len(tf.transforms) == nbody
        st = states[log]  # log_time is the state's sim time
        assert log == int(st["t"] * 1e9)
        pos, quat = _torso(tf)
        np.testing.assert_allclose(pos, st["qpos"][:3], atol=1e-6)
        np.testing.assert_allclose(quat, st["qpos"][3:7], atol=1e-6)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_recorded_run_has_scene_model_plots_attachment_and_metadata(short_run, recording) -> None:
    assert recording.encodings["/scene"] == ("protobuf", "foxglove.SceneUpdate")
    ids = {e.id for _, s in recording.messages["/scene"] for e in s.entities}
    assert {"feet", "com", "dcm", "contact_forces", "support_polygon"} <= ids
    assert {"planned_foothold", "reference_com", "controller_cop"} <= ids  # from the stack
    ((log, model),) = recording.messages["/robot_model"]
    assert log == 0
    assert {e.frame_id for e in model.entities} >= {"torso", "left_foot", "right_shin"}
    assert all(e.frame_locked for e in model.entities)
    plots = recording.messages["/plot/robot/state"]
    states = recording.messages["tele/tello/robot/state"]
    assert [p["left_foot_z"] for _, p in plots] == [s["foot_pos"][0][2] for _, s in states]
    assert "force_x" in recording.messages["/plot/human/haptic_sent"][0][1]
    assert recording.attachments["tello.xml"] == (ROBOT_DIR / "tello.xml").read_bytes()
    run = json.loads((short_run / "run.json").read_text())
    meta = recording.metadata
    assert meta["run"]["git_commit"] == (run["git_commit"] or "null")
    assert json.loads(meta["run"]["seeds"]) == run["seeds"]
    assert "[recorder]" in meta["config"]["recorder"]
    assert "sim time" in meta["time_base"]["log_time"]


def test_the_shipped_layout_is_current_and_plots_recorded_fields() -> None:
    from deploy.foxglove_layout import LAYOUT_FILE, layout_json

    assert LAYOUT_FILE.read_text() == layout_json(), "run python -m deploy.foxglove_layout"
    view = FoxgloveView(Keys(), load_robot(), ServiceConfig().omega_robot)
    fields = {
        view.plot_topic(topic): set(json.loads(view.schemas[f"telelocomotion.flat.{kind}"].data)[
            "properties"])
        for topic, kind in (("tele/tello/robot/state", "RobotState"),
                            ("tele/tello/human/state", "HumanState"),
                            ("tele/tello/reference", "Reference"),
                            ("tele/tello/human/haptic", "HapticCommand"),
                            ("tele/tello/human/haptic_sent", "HapticCommand"))
    }  # fmt: skip
    text = LAYOUT_FILE.read_text()
    paths = [p["value"] for p in _values(json.loads(text))]
    assert len(paths) >= 10
    for path in paths:
        topic, name = path.rsplit(".", 1)
        assert name in fields[topic], path
    assert '"panelType": "ThreeDee"' in text and '"/scene"' in text


def _values(node):
    if isinstance(node, dict):
        if "value" in node and "timestampMethod" in node:
            yield node
        for v in node.values():
            yield from _values(v)
    elif isinstance(node, list):
        for v in node:
            yield from _values(v)


def dcm_rms(run, axis: int) -> float:
    """The report's normalised DCM error RMS, recomputed from the tables (docs/analysis.md)."""
    cfg = ServiceConfig()
    h, w = cfg.robot_model.lip_height, cfg.omega_robot
    robot, ref = run["robot/state"], run["reference"]
    robot, ref = robot[robot["tick"] >= 0], ref[ref["tick"] >= 0]
    xi_r = (robot["com_pos"][:, axis] + robot["com_vel"][:, axis] / w) / h
    xi_d = (ref["com_pos"][:, axis] + ref["com_vel"][:, axis] / w) / h
    at = np.interp(robot["t"], ref["t"], xi_d)
    keep = (robot["tick"] >= ref["tick"][0]) & (robot["tick"] <= ref["tick"][-1])
    return float(np.sqrt(np.mean((xi_r[keep] - at[keep]) ** 2)))


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_load_run_reproduces_the_reports_metrics(short_run) -> None:
    from telelocomotion import load_run

    run = load_run(short_run)
    assert run.metrics is not None and run.record["mode"] == "lockstep"
    assert run.config["sim"]["robot"] == "tello"
    robot = run["robot/state"]
    assert robot["qpos"].shape[1:] == (17,) and np.all(np.diff(robot["tick"]) > 0)
    walking = robot[robot["tick"] >= 0]
    x = walking["com_pos"][:, 0]
    assert x[-1] - x[0] == pytest.approx(run.metrics["distance_x_m"], abs=1e-9)
    for axis, name in ((0, "sagittal"), (1, "frontal")):
        assert dcm_rms(run, axis) == pytest.approx(run.metrics["dcm_error_rms"][name], abs=1e-9)
    assert any(e["kind"] == "scenario" for e in run.events)
    assert run.topics("Health") and "human/haptic_sent" in run.tables
    with pytest.raises(KeyError, match="no topic 'nope'; recorded: controller/status"):
        run["nope"]


def test_load_run_names_a_folder_without_a_recording(tmp_path) -> None:
    from telelocomotion import load_run

    with pytest.raises(FileNotFoundError, match=r"no session\.mcap"):
        load_run(tmp_path)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_video_of_a_run_is_an_h264_mp4_that_moves(short_run) -> None:
    import ctypes.util

    import imageio_ffmpeg

    if not (ctypes.util.find_library("EGL") or ctypes.util.find_library("OSMesa")):
        pytest.skip("needs EGL or libosmesa6 (make video installs it)")
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    env.pop("MUJOCO_GL", None)  # render.py picks the headless backend itself
    env.pop("DISPLAY", None)
    cmd = [sys.executable, "-m", "deploy.cli", "video", str(short_run), "--max-seconds", "1",
           "--fps", "20"]  # fmt: skip
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=280)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "21 frames, 640x360" in p.stdout and "frames/s" in p.stdout
    reader = imageio_ffmpeg.read_frames(str(short_run / "video.mp4"))
    meta = next(reader)
    assert meta["codec"] == "h264" and meta["size"] == (640, 360) and meta["fps"] == 20.0
    assert meta["duration"] == pytest.approx(1.05, abs=0.06)
    frames = [np.frombuffer(b, np.uint8).reshape(360, 640, 3) for b in reader]
    assert len(frames) == 21
    text = (slice(0, 20), slice(0, 120))  # the overlay's first line: the sim time
    assert np.abs(frames[0][text].astype(int) - frames[-1][text]).mean() > 1.0
    robot = (slice(60, 300), slice(220, 420))  # the robot stepping, mid frame
    assert np.abs(frames[0][robot].astype(int) - frames[10][robot]).mean() > 0.5


def test_video_rejects_bad_sizes_in_one_line(tmp_path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "deploy.cli", "video", str(tmp_path), "--width", "641"]
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip() == (
        "telelocomotion video: --fps must be > 0, --width and --height even and at least 16"
    )
