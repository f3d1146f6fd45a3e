"""End to end: the launcher and every service as real processes over real Zenoh and UDP."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from common.recording import read_records
from deploy.compose import load_compose

pytestmark = [pytest.mark.alone, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _max_tick(mcap: Path, topic: str = "/robot/state") -> int:
    """The newest tick recorded on ``topic`` so far, from the log times (sim time) alone:
    a look must be quick, or a fast run ends before the test sees it walk."""
    from mcap.stream_reader import StreamReader

    if not mcap.exists():
        return -1
    newest, robot = -1, set()
    with open(mcap, "rb") as fh:
        records = StreamReader(fh, skip_magic=False, emit_chunks=False).records
        with contextlib.suppress(Exception):  # a chunk still being written ends the look
            for rec in records:
                name = type(rec).__name__
                if name == "Channel" and rec.topic.endswith(topic):
                    robot.add(rec.id)
                elif name == "Message" and rec.channel_id in robot:
                    newest = max(newest, round(rec.log_time / 1e6))
    return newest


def _kill_tree(proc: subprocess.Popen) -> None:
    """A failed test must not leave services behind (each runs in its own session)."""
    if proc.poll() is None:
        for kid in _children(proc.pid):
            with contextlib.suppress(OSError):
                os.kill(kid, signal.SIGKILL)
        proc.kill()


def _launch(scenario: str, out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "run", "--scenario", scenario, "--out", str(out),
         "--quiet", *extra],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip


def _wait_tick(mcap: Path, tick: int, proc: subprocess.Popen, timeout: float) -> None:
    end = time.monotonic() + timeout
    while _max_tick(mcap) < tick:
        assert proc.poll() is None, proc.stdout.read().decode()
        assert time.monotonic() < end, f"the robot did not reach tick {tick} in {timeout} s"
        time.sleep(2.0)  # each look parses the whole recording so far


def test_launcher_stand_then_sigterm(tmp_path) -> None:
    out = tmp_path / "stand"
    proc = _launch("stand", out)
    try:
        _wait_tick(out / "session.mcap", 1500, proc, timeout=120)
        kids = _children(proc.pid)
        # router, recorder, robot_side (sim + controller), hmi_side (gateway + reference),
        # pilot: the default placement (deploy/placement.py)
        assert len(kids) == 5, kids
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=30)
        gone_after = time.monotonic() - t0
        log = proc.stdout.read().decode()
    finally:
        _kill_tree(proc)
    assert not [k for k in kids if _alive(k)]
    assert code == 0, log
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"] == "interrupted"
    assert set(metrics["exit_codes"].values()) == {0}, metrics["exit_codes"]
    assert metrics["sim_time_s"] > 1.0 and not metrics["fell"]
    assert _max_tick(out / "session.mcap") > 1500  # the MCAP is readable to its end
    print(f"stopped in {gone_after:.2f} s (services within the launcher's 5 s grace)")


def _kill_mid_walk(proc: subprocess.Popen, out: Path, *needles: bytes) -> tuple[int, str]:
    """SIGKILL the one child process whose command line has every needle, once the robot
    is 5 s into the walk; the launcher's exit code and output (nothing may hang)."""
    try:
        _wait_tick(out / "session.mcap", 5000, proc, timeout=180)
        victims = [
            k for k in _children(proc.pid)
            if all(n in Path(f"/proc/{k}/cmdline").read_bytes() for n in needles)
        ]  # fmt: skip
        assert len(victims) == 1, victims
        os.kill(victims[0], signal.SIGKILL)
        code = proc.wait(timeout=60)
        return code, proc.stdout.read().decode()
    finally:
        _kill_tree(proc)


def test_killing_the_robot_side_process_mid_walk_is_safe(tmp_path) -> None:
    """The default placement, in realtime (the pilot streams on, as a cRIO does): sim and
    controller die together (one process); the HMI side sees the robot go stale and the
    force on the pilot goes to zero and stays there."""
    out = tmp_path / "kill-robot-side"
    proc = _launch("velocity-tracking", out, "--mode", "realtime")
    code, log = _kill_mid_walk(proc, out, b"deploy.group", b"services.sim")
    assert code == 1 and "robot_side (sim, controller) exited unexpectedly" in log, log
    recs = list(read_records(out / "session.mcap"))
    sent = [r.data for r in recs if r.topic.endswith("/human/haptic_sent")]
    tail = sent[-20:]
    assert tail and all(np.allclose(s["force"], 0.0) for s in tail), tail[-1:]
    assert tail[-1]["flags"] & 2, tail[-1]  # HapticFlags.STALE: no robot any more


def test_killing_the_controller_mid_walk_is_safe(tmp_path) -> None:
    out = tmp_path / "kill"
    proc = _launch("velocity-tracking", out, "--placement", "split")  # the controller alone
    code, log = _kill_mid_walk(proc, out, b"services.controller")
    assert code == 1 and "controller exited unexpectedly" in log, log
    events = json.loads((out / "events.json").read_text())
    sim_faults = [e for e in events if e["kind"] == "fault" and e["source"] == "sim"]
    assert sim_faults, "the sim reported no fault"
    fault_tick = sim_faults[0]["tick"]
    recs = list(read_records(out / "session.mcap"))
    # The sim damps: the robot state keeps advancing after the fault.
    assert max(r.data["tick"] for r in recs if r.kind == "RobotState") > fault_tick + 200
    # The gateway's force on the pilot went to zero and stayed there, flagged as a fault.
    sent = [r.data for r in recs if r.topic.endswith("/human/haptic_sent")]
    assert sent, "no record of the force sent"
    tail = sent[-20:]
    assert all(np.allclose(s["force"], 0.0) for s in tail), tail[-1]
    assert tail[-1]["flags"] & 4, tail[-1]  # HapticFlags.FAULT
    # The recording has the fault events too.
    assert any(r.kind == "Event" and r.data["kind"] == "fault" for r in recs)


_STARTER = """
import sys, time
from common.config import ServiceConfig, ZenohConfig
from common.runtime.client import LivelinessWatch, control
from common.runtime.node import Node
node = Node("starter", ServiceConfig(zenoh=ZenohConfig(connect=[sys.argv[1]],
                                                       listen=["tcp/10.213.77.2:0"])))
watch = LivelinessWatch(node.session, node.keys)
want = {"recorder", "sim", "controller", "reference", "hmi_gateway", "pilot"}
end = time.monotonic() + 90
while not want <= watch.update():
    assert time.monotonic() < end, f"not alive: {want - watch.alive}"
    time.sleep(0.05)
time.sleep(1.0)
for name in ("sim", "pilot"):
    assert control(node.session, node.keys, name, "start", timeout=5.0).get("ok"), name
watch.undeclare()
node.close()
"""


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


@pytest.fixture
def two_hosts():
    """Two network namespaces joined by a veth pair: hmi 10.213.77.1, sim 10.213.77.2."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (ip)")
    tag = uuid.uuid4().hex[:6]
    hmi, sim = f"tlh{tag}", f"tls{tag}"
    try:
        _ip("netns", "add", hmi)
        _ip("netns", "add", sim)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create network namespaces here: {exc.stderr.decode().strip()}")
    try:
        _ip("link", "add", f"vh{tag}", "type", "veth", "peer", "name", f"vs{tag}")
        _ip("link", "set", f"vh{tag}", "netns", hmi)
        _ip("link", "set", f"vs{tag}", "netns", sim)
        for ns, dev, addr in (
            (hmi, f"vh{tag}", "10.213.77.1/30"),
            (sim, f"vs{tag}", "10.213.77.2/30"),
        ):
            _ip("-n", ns, "addr", "add", addr, "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield hmi, sim
    finally:
        for ns in (hmi, sim):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_two_hosts_over_a_veth_pair(two_hosts, tmp_path) -> None:
    hmi, sim = two_hosts
    router = "tcp/10.213.77.2:7447"
    env = {
        "TL_ROUTER": router, "TL_ROUTER_LISTEN": router, "TL_OUT": str(tmp_path),
        "TL_SCENARIO": "step-in-place", "TL_MODE": "lockstep", "TL_WAIT_FOR_START": "true",
        "TL_HMI_PORT": "54003", "TL_HMI_BIND": "127.0.0.1",
    }  # fmt: skip
    placement = {"router": sim, "recorder": sim, "sim": sim, "controller": sim,
                 "reference": sim, "hmi_gateway": hmi, "pilot": hmi}  # fmt: skip
    listen = {sim: "tcp/10.213.77.2:0", hmi: "tcp/10.213.77.1:0"}
    procs: dict[str, subprocess.Popen] = {}
    penv = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    try:
        for spec in load_compose(env, profiles={"pilot"}):
            ns = placement[spec.name]
            argv = [a.replace("tcp/127.0.0.1:0", listen[ns]) for a in spec.argv]
            procs[spec.name] = subprocess.Popen(
                ["ip", "netns", "exec", ns, *argv], cwd=ROOT, env=penv,
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            )  # fmt: skip
            if spec.name == "router":
                time.sleep(1.0)
        # The launcher's start gate, sent from the sim PC's side once every peer is up.
        starter = subprocess.run(
            ["ip", "netns", "exec", sim, sys.executable, "-c", _STARTER, router],
            cwd=ROOT, env=penv, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert starter.returncode == 0, starter.stdout + starter.stderr
        mcap = tmp_path / "session.mcap"
        end = time.monotonic() + 150
        while _max_tick(mcap, "/human/state") < 1500 or _max_tick(mcap) < 1500:
            dead = [n for n, p in procs.items() if p.poll() is not None]
            assert not dead, {n: procs[n].stderr.read().decode()[-2000:] for n in dead}
            assert time.monotonic() < end, "the split stack did not reach tick 1500"
            time.sleep(2.0)
    finally:
        for name in ("pilot", "hmi_gateway", "reference", "controller", "sim", "recorder",
                     "router"):  # fmt: skip
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
    codes = {n: p.returncode for n, p in procs.items()}
    assert set(codes.values()) == {0}, codes
    recs = list(read_records(tmp_path / "session.mcap"))
    kinds = {r.kind for r in recs}
    # HumanState crossed from the HMI namespace; Reference and RobotState stayed on the sim PC.
    assert {"HumanState", "Reference", "RobotState", "MotorCommand"} <= kinds
    assert not any(r.kind == "Event" and r.data["kind"] == "fall" for r in recs)
