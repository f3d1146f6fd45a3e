"""Two machines, for real: the HMI PC and the simulation PC as two network namespaces.

Two namespaces joined by a veth pair (10.231.N.0/30, N drawn per run) stand in for the lab's
two PCs. Every process is started with the commands of deploy/hosts/README.md, in its order,
in realtime, from the namespace of its machine; the test is the operator: it starts the sim's
clock, engages the reference while the pilot (``stand-then-walk``, over ``tello-hmi`` at
1 kHz) stands, and after the walk stops everything in the README's reverse order.

Needs root and ``ip netns`` (skipped otherwise); slow (about a minute, one realtime stack).
"""

from __future__ import annotations

import json
import os
import random
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = str(ROOT / ".venv" / "bin" / "python") if (ROOT / ".venv").exists() else sys.executable
SIM_TOML = "deploy/hosts/sim-pc.toml"
HMI_TOML = "deploy/hosts/hmi-pc.toml"


def _netns_available() -> str | None:
    """None when the test can run, else why not."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "needs root (network namespaces)"
    if shutil.which("ip") is None:
        return "needs iproute2's `ip`"
    probe = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"`ip netns` is not available: {probe.stderr.strip()}"
    return None


_why_not = _netns_available()
pytestmark = [
    pytest.mark.alone,
    pytest.mark.slow,
    # realtime on a shared 2-core VM: one rerun of a failed run (docs/results.md)
    pytest.mark.flaky(reruns=1),
    pytest.mark.skipif(_why_not is not None, reason=f"two-host test: {_why_not}"),
]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    """(sim namespace, its address, hmi namespace, its address); deleted afterwards."""
    tag = f"{os.getpid() % 100000}{random.randrange(1000):03d}"
    sim, hmi = f"tl-sim-{tag}", f"tl-hmi-{tag}"
    veth_s, veth_h = f"tls{tag}"[:15], f"tlh{tag}"[:15]
    n = random.randrange(256)
    sim_ip, hmi_ip = f"10.231.{n}.1", f"10.231.{n}.2"
    made: list[str] = []
    try:
        for ns in (sim, hmi):
            _ip("netns", "add", ns)
            made.append(ns)
        _ip("link", "add", veth_s, "netns", sim, "type", "veth", "peer", "name", veth_h,
            "netns", hmi)  # fmt: skip
        for ns, dev, addr in ((sim, veth_s, sim_ip), (hmi, veth_h, hmi_ip)):
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield sim, sim_ip, hmi, hmi_ip
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth pair, and the pair
            subprocess.run(["ip", "netns", "delete", ns], capture_output=True)


class Host:
    """Processes started in one namespace, logs in tmp_path."""

    def __init__(self, ns: str, logs: Path) -> None:
        self.ns, self.logs = ns, logs
        self.procs: dict[str, subprocess.Popen] = {}

    def cmd(self, *args: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns, PY, "-m", "deploy.cli", *args]

    def start(self, name: str, *args: str) -> subprocess.Popen:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(self.logs / f"{name}.log", "wb") as log:
            p = subprocess.Popen(
                self.cmd(*args), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=env
            )
        self.procs[name] = p
        return p

    def run(self, *args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
        return subprocess.run(
            self.cmd(*args), cwd=ROOT, capture_output=True, text=True, timeout=timeout
        )

    def operator(self, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """`telelocomotion ARGS` run from this host (ctl waits for the route itself)."""
        cmd = ["ip", "netns", "exec", self.ns, PY, "-m", "deploy.cli", *args]
        return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _ctl(host: Host, router: str, service: str, op: str, *args: str, tries: int = 8) -> dict:
    """`telelocomotion ctl` from a namespace; the ops used here are idempotent: retry."""
    reply: dict = {}
    for _ in range(tries):
        try:
            r = host.operator("ctl", service, op, *args, "--router", router)
        except subprocess.TimeoutExpired:
            reply = {"ok": False, "error": "no reply: ctl took over 60 s"}
            continue
        try:
            reply = json.loads(r.stdout)
        except ValueError:
            reply = {"ok": False, "error": f"rc {r.returncode}: {r.stdout} {r.stderr}"}
        if "no reply" not in str(reply.get("error", "")):
            break
        time.sleep(0.2)
    return reply


def _wait_alive(host: Host, router: str, name: str, proc: subprocess.Popen, within: float = 30.0):
    """A service is up when it answers its `status` control request."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"{name} exited with {proc.returncode}"
        if _ctl(host, router, name, "status", tries=1).get("ok"):
            return
        time.sleep(0.3)
    raise AssertionError(f"{name} not up within {within} s")


def _tails(logs: Path, n: int = 40) -> str:
    out = []
    for f in sorted(logs.glob("*.log")):
        lines = f.read_text(errors="replace").splitlines()[-n:]
        out.append(f"----- {f.name} (last {len(lines)} lines)\n" + "\n".join(lines))
    return "\n".join(out)


def test_two_hosts_stand_engage_walk(two_hosts, tmp_path) -> None:
    sim_ns, sim_ip, hmi_ns, _hmi_ip = two_hosts
    logs = tmp_path / "logs"
    run = tmp_path / "run"
    logs.mkdir()
    run.mkdir()
    router = f"tcp/{sim_ip}:7447"
    sim, hmi = Host(sim_ns, logs), Host(hmi_ns, logs)
    connect = f'zenoh.connect=["{router}"]'
    rt = ("--mode", "realtime")
    timings: dict[str, float] = {}
    ok = False
    try:
        # -- sim PC (deploy/hosts/README.md): the router, then the services ----------------
        p = sim.start("router", "router", "--listen", "tcp/0.0.0.0:7447")
        deadline = time.monotonic() + 15
        while "listening" not in (logs / "router.log").read_text():
            assert p.poll() is None and time.monotonic() < deadline, "router did not start"
            time.sleep(0.1)
        # Both "PCs" share this machine's 2 cores: the normal policy, not the host files'
        # SCHED_FIFO (measured here: at FIFO, pinned as compose.yaml pins, a service waits
        # behind another of its CPU, the pilot's packets gap 50 ms and the robot fell in both
        # runs; at the normal policy it fell in 2 runs of 4, both under a load average of 6-7
        # from other work on the machine).
        robot_cpu = human_cpu = "timing.rt_priority=0"

        def service_args(name: str, sets: list[str]) -> list[str]:
            args = [name, "--config", SIM_TOML, *rt, "--set", connect]
            for s in sets:
                args += ["--set", s]
            return args

        rec = ["service", *service_args("recorder", [f'recorder.path="{run / "session.mcap"}"',
                                                     human_cpu])]  # fmt: skip
        _wait_alive(sim, router, "recorder", sim.start("recorder", *rec))
        # sim and controller: one process (`telelocomotion group`, the README's command)
        members = [service_args("sim", ["timing.wait_for_start=true", robot_cpu]),
                   service_args("controller", [robot_cpu])]  # fmt: skip
        group = ["group", *[a for m in members for a in ("--member", shlex.join(m))]]
        robot = sim.start("robot_side", *group)
        _wait_alive(sim, router, "sim", robot)
        _wait_alive(sim, router, "controller", robot)
        ref = ["service", *service_args("reference", [human_cpu])]
        _wait_alive(sim, router, "reference", sim.start("reference", *ref))
        # the robot's clock starts once its controller listens (README: `ctl sim start`)
        reply = _ctl(sim, router, "sim", "start")
        assert reply.get("ok"), reply
        t_clock = time.monotonic()
        # -- HMI PC: the gateway, then the virtual pilot as the cRIO (tello-hmi, 1 kHz) ----
        codec = "codec.name=tello-hmi"
        hmi_args = ["--config", HMI_TOML, *rt, "--set", connect, "--set", codec]
        hmi_args += ["--set", human_cpu]
        _wait_alive(hmi, router, "hmi_gateway",
                    hmi.start("hmi_gateway", "service", "hmi_gateway", *hmi_args))  # fmt: skip
        pilot = hmi.start(
            "pilot", "service", "pilot", *hmi_args, "--set", "pilot.scenario=stand-then-walk"
        )
        t_pilot = time.monotonic()  # the scenario's clock starts within its start-up
        # -- the operator engages at once: the pilot stands its first 5 s, and the reference
        # couples it at the first safe moment of that stand (pilot data fresh, in DSP for
        # 0.2 s, near still). (A `ctl` is a fresh Python process: seconds on this machine.)
        reply = _ctl(sim, router, "reference", "engage")
        assert reply.get("ok"), reply
        t_engage = time.monotonic()
        timings["engage_sent_s"] = t_engage - t_pilot
        _wait_alive(hmi, router, "pilot", pilot)
        t_up = time.monotonic()  # the pilot's loop (and scenario) runs, at the latest
        timings["pilot_up_s"] = t_up - t_pilot
        engagement = -1
        while time.monotonic() - t_engage < 20:
            h = _ctl(sim, router, "reference", "status").get("health", {})
            engagement = h.get("counters", {}).get("engagement", -1)
            if engagement == 2:
                break
            time.sleep(0.5)
        assert engagement == 2, f"reference engagement {engagement} (2 = engaged)"
        timings["engaged_s"] = time.monotonic() - t_pilot
        # the walk: 5 s standing, then 20 s at 0.2 m/s; 1 s more to see it end
        time.sleep(max(0.0, t_up + 26.0 - time.monotonic()))
        status = sim.operator("status", "--router", router, "--wait", "1.5")
        print(status.stdout)
        gw = _ctl(hmi, router, "hmi_gateway", "status").get("health", {})
        ref = _ctl(sim, router, "reference", "status").get("health", {})
        gw_counters = gw.get("counters", {})
        assert gw_counters.get("packets_accepted", 0) > 20000, gw_counters
        assert gw_counters.get("packets_rejected") == 0, gw_counters
        assert ref.get("counters", {}).get("engagement") == 2, ref
        timings["run_s"] = time.monotonic() - t_clock
        # -- the operator disengages: the robot comes to rest, the reference stands by ------
        reply = _ctl(sim, router, "reference", "disengage")
        assert reply.get("ok"), reply
        t_dis = time.monotonic()
        while time.monotonic() - t_dis < 15:
            h = _ctl(sim, router, "reference", "status").get("health", {})
            engagement = h.get("counters", {}).get("engagement", -1)
            if engagement == 0:
                break
            time.sleep(0.2)
        assert engagement == 0, f"reference engagement {engagement} after disengage (0 = standby)"
        timings["standby_after_disengage_s"] = time.monotonic() - t_dis
        # -- stop, in the README's reverse order --------------------------------------------
        order = [(hmi, "pilot"), (hmi, "hmi_gateway"), (sim, "reference"), (sim, "robot_side"),
                 (sim, "recorder"), (sim, "router")]  # fmt: skip
        codes = {}
        for host, name in order:
            proc = host.procs[name]
            proc.send_signal(signal.SIGTERM)
            t0 = time.monotonic()
            try:
                codes[name] = proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                codes[name] = "timeout"
            timings[f"stop_{name}_s"] = round(time.monotonic() - t0, 2)
        assert all(c == 0 for c in codes.values()), codes
        assert all(timings[f"stop_{n}_s"] < 5.0 for _h, n in order), timings
        # -- what was recorded: the walk, no fall, the codec ------------------------------------
        gw_log = (logs / "hmi_gateway.log").read_text()
        assert "codec tello-hmi" in gw_log
        rep = subprocess.run(
            [PY, "-m", "deploy.cli", "report", str(run)],
            cwd=ROOT, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert rep.returncode == 0, rep.stdout + rep.stderr
        metrics = json.loads((run / "metrics.json").read_text())
        print("distance_x_m", metrics["distance_x_m"], "rtf", metrics.get("rtf"))
        from common.recording import load_by_kind

        by_kind = load_by_kind(run / "session.mcap")
        falls = [e for e in by_kind.get("Event", []) if e["kind"] == "fall"]
        assert not falls, falls
        assert not metrics["fell"]
        assert metrics["distance_x_m"] >= 3.0, metrics["distance_x_m"]
        ok = True
    finally:
        for host in (hmi, sim):
            for proc in host.procs.values():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
        for host in (hmi, sim):
            for proc in host.procs.values():
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        print("timings [s]", json.dumps({k: round(v, 2) for k, v in timings.items()}))
        if not ok:
            print(_tails(logs))
