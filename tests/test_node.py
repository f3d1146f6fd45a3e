"""The Zenoh runtime against a real router on loopback."""

from __future__ import annotations

import contextlib
import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common.config import ServiceConfig
from common.messages import (
    MESSAGE_TYPES,
    ControllerStatus,
    Event,
    Health,
    HumanState,
    Message,
    RobotState,
)
from common.runtime.client import LivelinessWatch, Subscription, alive_services, control
from common.runtime.inputs import LockstepTimeout
from common.runtime.node import Node
from common.runtime.pacing import Pacer

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]


def sample(cls: type[Message], rng: np.random.Generator, tick: int = 7) -> Message:
    """A message of ``cls`` with every array filled with random numbers."""
    import dataclasses

    kwargs = {}
    for f in dataclasses.fields(cls):
        shape = f.metadata.get("shape")
        if shape is None:
            continue
        if f.metadata["dtype"].kind == "b":
            kwargs[f.name] = rng.random(shape) > 0.5
        else:
            kwargs[f.name] = rng.normal(size=shape)
    if cls is Event:
        kwargs.update(kind="touchdown", source="test", payload={"side": 1, "x": 0.25})
    if cls is Health:
        kwargs.update(service="sim", state="active", counters={"received": 3})
    if cls is ControllerStatus:
        kwargs.update(state="walk", qp_iterations=9)
    return cls(seq=3, tick=tick, t=tick * 1e-3, **kwargs)


class Plain(Node):
    SERVICE = "plain"

    def __init__(self, name: str, cfg: ServiceConfig) -> None:
        super().__init__(name, cfg)


def wait_until(pred, timeout: float = 5.0, period: float = 0.01) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return pred()


def test_two_nodes_exchange_every_message_type(make_cfg) -> None:
    rng = np.random.default_rng(1)
    a = Plain("a", make_cfg(ServiceConfig))
    b = Plain("b", make_cfg(ServiceConfig))
    try:
        inputs = {}
        pubs = {}
        for cls in MESSAGE_TYPES:
            key = f"{a.keys.ns}/test/{cls.KIND}"
            inputs[cls] = b.fifo_input(key, cls)
            pubs[cls] = a.publisher(key, qos="event")
        for cls in MESSAGE_TYPES:
            msg = sample(cls, rng)
            got: list[Message] = []

            def arrived(cls=cls, msg=msg, got=got) -> bool:
                pubs[cls].put(msg)
                time.sleep(0.02)
                got.extend(inputs[cls].drain())
                return bool(got)

            assert wait_until(arrived, timeout=5.0), f"{cls.KIND} never arrived"
            # the publisher numbers what it puts (the one place a seq is set)
            assert got[0] == msg.replace(seq=got[0].seq) and got[0].seq >= 1, cls.KIND
            assert isinstance(got[0], cls)
    finally:
        a.close()
        b.close()


def test_bad_payload_is_counted_not_raised(make_cfg) -> None:
    a = Plain("a", make_cfg(ServiceConfig))
    b = Plain("b", make_cfg(ServiceConfig))
    try:
        key = f"{a.keys.ns}/test/raw"
        inp = b.latest_input(key, RobotState)
        pub = a.publisher(key, qos="event")
        good = RobotState(tick=1)

        def good_arrives() -> bool:
            pub.put(good)
            return inp.wait(0.05) is not None

        assert wait_until(good_arrives)
        time.sleep(0.1)
        inp.poll()
        # A ring of one keeps only the newest sample: send the bad ones one at a time.
        for n, bad in enumerate((b"\x93\x01\x02", HumanState().to_bytes(), b"\xc1"), 1):
            pub.put_bytes(bad)
            assert wait_until(lambda n=n: inp.poll() is None and inp.rejected >= n)
        assert b.counters["rejected"] == 3
        assert inp.latest == good.replace(seq=inp.latest.seq)  # numbered by its publisher
    finally:
        a.close()
        b.close()


def test_control_queryable(make_cfg) -> None:
    from tests.node_proc import EchoNode

    node = EchoNode(make_cfg(ServiceConfig))
    node.start()
    client = Plain("client", make_cfg(ServiceConfig))
    try:
        assert wait_until(lambda: "echo" in alive_services(client.session, client.keys, 0.5))
        reply = control(client.session, client.keys, "echo", "add", a=2, b=3)
        assert reply == {"ok": True, "sum": 5}
        bad = control(client.session, client.keys, "echo", "explode")
        assert bad["ok"] is False and "unknown op" in bad["error"]
        status = control(client.session, client.keys, "echo", "status")
        assert status["ok"] and status["health"]["service"] == "echo"
    finally:
        node.stop()
        assert node.join(2.0)
        client.close()


def _spawn(endpoint: str, *extra: str, prefix: tuple[str, ...] = ()) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [*prefix, sys.executable, "-m", "tests.node_proc", "--connect", endpoint, *extra],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


@contextlib.contextmanager
def _watched_echo(make_cfg, endpoint: str, *extra: str, prefix: tuple[str, ...] = ()):
    """A subprocess echo node that is alive, and a liveliness watch on it; killed at exit."""
    watcher = Plain("watcher", make_cfg(ServiceConfig))
    watch = LivelinessWatch(watcher.session, watcher.keys)
    proc = _spawn(endpoint, *extra, prefix=prefix)
    try:
        assert wait_until(lambda: "echo" in watch.update(), timeout=10.0), proc.stderr
        yield proc, watch
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        watch.undeclare()
        watcher.close()


def test_subprocess_node_exits_cleanly_on_sigterm(make_cfg, router_endpoint) -> None:
    with _watched_echo(make_cfg, router_endpoint) as (proc, watch):
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=5.0)
        elapsed = time.monotonic() - t0
        assert code == 0, proc.stderr.read().decode()
        assert elapsed < 2.0, f"took {elapsed:.2f} s to exit"
        assert wait_until(lambda: "echo" not in watch.update(), timeout=2.0)


def test_killed_node_liveliness_disappears_within_1s(make_cfg, router_endpoint) -> None:
    with _watched_echo(make_cfg, router_endpoint) as (proc, watch):
        proc.kill()
        t0 = time.monotonic()
        assert wait_until(lambda: "echo" not in watch.update(), timeout=1.0, period=0.005)
        print(f"token gone {1e3 * (time.monotonic() - t0):.1f} ms after SIGKILL")


def test_in_process_node_leaves_no_thread(make_cfg) -> None:
    from tests.node_proc import EchoNode

    before = set(threading.enumerate())
    node = EchoNode(make_cfg(ServiceConfig))
    node.start()
    time.sleep(0.1)
    node.stop()
    assert node.join(2.0)
    node._service_thread.join(2.0)
    left = [t for t in threading.enumerate() if t not in before]
    assert left == [], left


class Pinger(Node):
    """Publishes tick k, waits for the pong of tick k, 10 000 times."""

    def __init__(self, cfg: ServiceConfig, n: int) -> None:
        super().__init__("pinger", cfg)
        self.n = n
        self.out = self.publisher(f"{self.keys.ns}/test/ping")
        self.back = self.lockstep_input(f"{self.keys.ns}/test/pong", RobotState)
        self.got: list[int] = []

    def loop(self) -> None:
        for k in range(self.n):
            self.out.put(RobotState(tick=k))
            msg = self.back.wait_for(k)
            self.got.append(msg.tick)
        self.stopping.set()


class Ponger(Node):
    def __init__(self, cfg: ServiceConfig, n: int) -> None:
        super().__init__("ponger", cfg)
        self.n = n
        self.inp = self.lockstep_input(f"{self.keys.ns}/test/ping", RobotState)
        self.out = self.publisher(f"{self.keys.ns}/test/pong")

    def loop(self) -> None:
        for k in range(self.n):
            msg = self.inp.wait_for(k)
            self.out.put(RobotState(tick=msg.tick, qpos=msg.qpos))


def test_lockstep_delivers_10000_ticks_in_order(make_cfg) -> None:
    n = 10_000
    ponger = Ponger(make_cfg(ServiceConfig), n)
    pinger = Pinger(make_cfg(ServiceConfig), n)
    # Let discovery finish before the first tick: lockstep assumes a connected graph.
    watch = LivelinessWatch(pinger.session, pinger.keys)
    assert wait_until(lambda: {"pinger", "ponger"} <= watch.update())
    watch.undeclare()
    time.sleep(0.3)
    t0 = time.monotonic()
    ponger.start()
    pinger.start()
    assert pinger.join(60.0), "pinger hung"
    ponger.stop()
    assert ponger.join(5.0)
    elapsed = time.monotonic() - t0
    assert pinger.exit_code == 0 and ponger.exit_code == 0
    assert pinger.got == list(range(n))
    print(f"{n} lockstep round trips in {elapsed:.2f} s ({1e6 * elapsed / n:.0f} us each)")


def test_lockstep_reorders_and_drops_old(make_cfg) -> None:
    node = Plain("solo", make_cfg(ServiceConfig))
    try:
        key = f"{node.keys.ns}/test/self"
        inp = node.lockstep_input(key, RobotState)
        pub = node.publisher(key)
        for k in (5, 3, 4, 1):
            pub.put(RobotState(tick=k))
        assert inp.wait_for(-1) is None
        assert [inp.wait_for(k, timeout=2.0).tick for k in (3, 4, 5)] == [3, 4, 5]
        pub.put(RobotState(tick=6))
        assert inp.wait_for(6, timeout=2.0).tick == 6
        assert node.counters["stale"] == 1  # tick 1 arrived after tick 3 was wanted
    finally:
        node.close()


def test_lockstep_missing_input_is_a_fault_not_a_hang(make_cfg) -> None:
    node = Plain("waiter", make_cfg(ServiceConfig))
    observer = Plain("observer", make_cfg(ServiceConfig))
    try:
        events = Subscription(observer.session, observer.keys.events, Event)
        time.sleep(0.3)
        inp = node.lockstep_input(f"{node.keys.ns}/test/never", RobotState)
        t0 = time.monotonic()
        with pytest.raises(LockstepTimeout):
            inp.wait_for(0, timeout=0.2)
        elapsed = time.monotonic() - t0
        assert 0.19 <= elapsed < 1.0
        assert node.state == "faulted"
        assert wait_until(lambda: any(e.kind == "fault" for e in events.drain()), timeout=2.0)
    finally:
        node.close()
        observer.close()


def test_stop_wakes_a_blocked_lockstep_wait(make_cfg) -> None:
    class Blocked(Node):
        def __init__(self, cfg):
            super().__init__("blocked", cfg)
            self.inp = self.lockstep_input(f"{self.keys.ns}/test/nothing", RobotState)

        def loop(self) -> None:
            self.inp.wait_for(0, timeout=30.0)

    node = Blocked(make_cfg(ServiceConfig))
    node.start()
    time.sleep(0.1)
    t0 = time.monotonic()
    node.stop()
    assert node.join(2.0)
    assert time.monotonic() - t0 < 0.5
    assert node.exit_code == 0


def test_unmatched_publisher_skips_until_a_subscriber_comes(make_cfg) -> None:
    """only_when_matched: nothing encoded or sent without a subscriber, but the recording
    copy still goes; a subscriber that appears starts the stream, one that leaves stops it."""
    from dataclasses import replace

    cfg = make_cfg(ServiceConfig)
    a = Plain("a", replace(cfg, record=replace(cfg.record, every=5)))
    b = Plain("b", make_cfg(ServiceConfig))
    key = f"{a.keys.ns}/test/status"
    try:
        pub = a.publisher(key, qos="bulk", only_when_matched=True)
        rec = Subscription(b.session, a.keys.rec(key), ControllerStatus)
        copies: list[ControllerStatus] = []
        k = 0

        def ten_ticks() -> bool:
            nonlocal k
            for _ in range(10):
                assert pub.wanted(k) == (k % 5 == 0)
                pub.put(ControllerStatus(tick=k))
                k += 1
            time.sleep(0.02)
            copies.extend(rec.drain())
            return bool(copies)

        assert wait_until(ten_ticks, timeout=3.0), "recording copy lost"
        assert pub.sent == 0 and pub.skipped == k
        assert all(c.tick % 5 == 0 for c in copies)
        inp = b.fifo_input(key, ControllerStatus)
        assert wait_until(lambda: pub.matched, timeout=3.0), "the subscriber never matched"
        got: list[ControllerStatus] = []
        assert wait_until(
            lambda: pub.put(ControllerStatus(tick=11)) or got.extend(inp.drain()) or got,
            timeout=3.0,
        )
        assert got[0].tick == 11 and pub.sent >= 1
        inp.undeclare()
        b._inputs.remove(inp)
        assert wait_until(lambda: not pub.matched, timeout=3.0), "unmatching never seen"
        rec.undeclare()
    finally:
        a.close()
        b.close()


def test_health_is_published(make_cfg) -> None:
    from tests.node_proc import EchoNode

    node = EchoNode(make_cfg(ServiceConfig))
    observer = Plain("observer", make_cfg(ServiceConfig))
    health = Subscription(observer.session, observer.keys.health("echo"), Health)
    node.start()
    try:
        for _ in range(50):
            node.record_tick(1e-4)
        got: list[Health] = []
        assert wait_until(lambda: got.extend(health.drain()) or len(got) >= 3, timeout=3.0)
        assert got[-1].service == "echo" and got[-1].state == "active"
        assert got[-1].tick_p50_us == pytest.approx(100.0)
    finally:
        node.stop()
        node.join(2.0)
        observer.close()


def test_pacer_counts_overruns() -> None:
    pacer = Pacer(0.002)
    t0 = time.monotonic()
    for _ in range(10):
        pacer.wait()
    assert 0.015 < time.monotonic() - t0 < 0.1
    time.sleep(0.02)
    missed = pacer.wait()
    assert missed >= 5 and pacer.overruns == missed


def test_one_thread_zenoh_runtime(tmp_path) -> None:
    """A session opened with the default config runs zenoh on one worker thread."""
    script = (
        "import pathlib\n"
        "from common.config import ZenohConfig\n"
        "from common.runtime.session import open_session\n"
        "import time\n"
        "with open_session(ZenohConfig(connect=[], listen=['tcp/127.0.0.1:0'])):\n"
        "    for _ in range(200):  # the runtime's threads may start after open returns\n"
        "        tasks = pathlib.Path('/proc/self/task').glob('*/comm')\n"
        "        names = [p.read_text().strip() for p in tasks]\n"
        "        if any(n.startswith('app-') for n in names):\n"
        "            break\n"
        "        time.sleep(0.01)\n"
        "    print(' '.join(names))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"} | {"PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=60, check=True).stdout.split()  # fmt: skip
    pools = {name.split("-")[0] for name in out if "-" in name}
    assert "app" in pools, out
    assert not pools & {"rx", "tx", "acc", "net"}, out


_LAUNCHER = """
import sys, time
from pathlib import Path
from deploy.compose import ServiceSpec
from deploy.stack import Stack
stack = Stack({}, Path(sys.argv[2]), bound_to_launcher=sys.argv[3] == "1")
spec = ServiceSpec("echo", (sys.executable, "-m", "tests.node_proc", "--connect", sys.argv[1]))
print(stack.start(spec).popen.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("bound", [True, False])
def test_services_stop_when_the_launcher_is_killed(make_cfg, router_endpoint, tmp_path, bound):
    """A launcher killed with SIGKILL leaves no service behind (a clean SIGTERM stop), unless
    it is `up`, whose stack outlives it on purpose."""
    watcher = Plain("watcher", make_cfg(ServiceConfig))
    watch = LivelinessWatch(watcher.session, watcher.keys)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    launcher = subprocess.Popen(
        [sys.executable, "-c", _LAUNCHER, router_endpoint, str(tmp_path), "1" if bound else "0"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    pid = int(launcher.stdout.readline())
    try:
        assert wait_until(lambda: "echo" in watch.update(), timeout=10.0)
        launcher.kill()
        launcher.wait(5.0)
        gone = wait_until(lambda: "echo" not in watch.update(), timeout=5.0)
        assert gone == bound
        if bound:
            log = (tmp_path / "echo.log").read_text()
            assert "Traceback" not in log, log
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        watch.undeclare()
        watcher.close()


def _thread_policies(pid: int) -> list[tuple[str, int, int]]:
    """(name, scheduling policy, RT priority) of each thread of ``pid`` (from /proc)."""
    out = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as f:
            stat = f.read()
        fields = stat[stat.rindex(")") + 2 :].split()  # fields 3.. of proc(5)
        out.append((stat[stat.index("(") + 1 : stat.rindex(")")], int(fields[38]), int(fields[37])))
    return out


def _may_use_sched_fifo() -> bool:
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    probe = subprocess.run([sys.executable, "-c", code], capture_output=True)
    return probe.returncode == 0


# Without CAP_SYS_NICE (and RLIMIT_RTPRIO 0), as an ordinary user runs it: setpriv drops the
# capability from the child's bounding set where this test runs as root.
_NO_SYS_NICE = ("setpriv", "--bounding-set=-sys_nice")


@pytest.mark.parametrize("capability", ["as_is", "without_sys_nice"])
def test_rt_priority_puts_every_thread_of_a_service_on_sched_fifo(
    make_cfg, router_endpoint, capability: str
) -> None:
    prefix: tuple[str, ...] = ()
    allowed = _may_use_sched_fifo()
    if capability == "without_sys_nice":
        if shutil.which("setpriv") is None or os.geteuid() != 0:
            pytest.skip("needs root and setpriv to drop CAP_SYS_NICE (as_is covers the rest)")
        if resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0:
            pytest.skip("RLIMIT_RTPRIO allows SCHED_FIFO without the capability here")
        prefix, allowed = _NO_SYS_NICE, False
    with _watched_echo(make_cfg, router_endpoint, "--set", "timing.rt_priority=1",
                       prefix=prefix) as (proc, _watch):  # fmt: skip
        threads = _thread_policies(proc.pid)
        assert len(threads) >= 3, threads  # main, loop, service thread, and Zenoh's
        if allowed:
            assert all(p == os.SCHED_FIFO and prio == 1 for _, p, prio in threads), threads
            assert any(name.startswith("app-") for name, _, _ in threads), threads  # Zenoh's
        else:  # no CAP_SYS_NICE: the normal policy, and the service runs all the same
            assert all(p == os.SCHED_OTHER for _, p, _ in threads), threads
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5.0) == 0
        if not allowed:
            assert b"timing.rt_priority not applied" in proc.stderr.read()


def test_the_router_takes_the_stacks_rt_priority_and_a_bad_one_is_a_config_error() -> None:
    from tests.conftest import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    allowed = _may_use_sched_fifo()
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.router", "--listen", endpoint, "--rt-priority", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        assert b"listening" in proc.stdout.readline()
        threads = _thread_policies(proc.pid)
        if allowed:
            assert all(p == os.SCHED_FIFO and prio == 1 for _, p, prio in threads), threads
        else:
            assert all(p == os.SCHED_OTHER for _, p, _ in threads), threads
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5.0) == 0
        if not allowed:
            assert b"rt_priority not applied" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    bad = subprocess.run(
        [sys.executable, "-m", "deploy.router", "--listen", endpoint, "--rt-priority", "100"],
        capture_output=True, timeout=30,
    )  # fmt: skip
    assert bad.returncode == 2
    assert b"--rt-priority" in bad.stderr and b"1..99" in bad.stderr


@pytest.mark.parametrize("value", ["100", "-1"])
def test_bad_rt_priority_is_a_config_error(router_endpoint, value: str) -> None:
    from common.process import set_rt_priority

    with pytest.raises(ValueError, match=r"timing\.rt_priority .*allowed values: 0 .* 1\.\.99"):
        set_rt_priority(int(value), "test")
    proc = _spawn(router_endpoint, "--set", f"timing.rt_priority={value}")
    assert proc.wait(timeout=10.0) == 2
    assert b"timing.rt_priority" in proc.stderr.read()


def test_rt_scheduling_is_restored_and_zero_resets_an_inherited_policy() -> None:
    from common.process import rt_scheduling, set_rt_priority

    if not _may_use_sched_fifo():
        pytest.skip("SCHED_FIFO not permitted here (no CAP_SYS_NICE / RLIMIT_RTPRIO)")
    before = os.sched_getscheduler(0)
    with rt_scheduling(1, "test"):
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        set_rt_priority(0, "test")  # what a service started by the launcher does with 0
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
        set_rt_priority(1, "test")
    assert os.sched_getscheduler(0) == before


def _ask_echo(make_cfg, op: str) -> None:
    """Send ``op`` to the subprocess echo node until it answers ok."""
    client = Plain("client", make_cfg(ServiceConfig))
    try:
        # a new session learns the queryable's route shortly after it opens
        assert wait_until(
            lambda: control(client.session, client.keys, "echo", op, timeout=0.5)["ok"],
            timeout=10.0,
        )
    finally:
        client.close()


def _sigterm(proc: subprocess.Popen, timeout: float) -> tuple[int, float, str]:
    """SIGTERM ``proc``; its exit code, the seconds it took, its stderr."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    code = proc.wait(timeout=timeout)
    return code, time.monotonic() - t0, proc.stderr.read().decode()


def test_subprocess_node_with_a_wedged_loop_still_exits(make_cfg, router_endpoint) -> None:
    """A loop stuck where `stopping` cannot reach it must not hold the process forever."""
    from common.process import LOOP_JOIN_S

    with _watched_echo(make_cfg, router_endpoint) as (proc, watch):
        _ask_echo(make_cfg, "wedge")
        time.sleep(0.1)  # the loop takes the request, then blocks
        code, elapsed, err = _sigterm(proc, LOOP_JOIN_S + 3.0)
        assert code == 1, err
        assert "did not stop" in err
        assert LOOP_JOIN_S - 0.1 < elapsed < LOOP_JOIN_S + 2.0, elapsed
        assert wait_until(lambda: "echo" not in watch.update(), timeout=2.0)


def test_a_teardown_that_holds_the_gil_still_ends_the_process(make_cfg, router_endpoint) -> None:
    """Where neither the join bound nor the close bound can run (the GIL held by a blocked
    native call), the exit watchdog ends the process, with every thread's traceback."""
    from common.process import EXIT_WATCHDOG_S

    with _watched_echo(make_cfg, router_endpoint) as (proc, _watch):
        _ask_echo(make_cfg, "hold_gil_at_stop")
        code, elapsed, err = _sigterm(proc, EXIT_WATCHDOG_S + 5.0)
        assert code == 1, err
        assert "Timeout" in err and "in on_stop" in err, err
        assert EXIT_WATCHDOG_S - 0.2 < elapsed < EXIT_WATCHDOG_S + 2.0, elapsed


@pytest.mark.parametrize("blocks", [True, False])
def test_a_blocked_session_close_does_not_hold_the_process(blocks: bool) -> None:
    """zenoh's close can block (eclipse-zenoh/zenoh#1267): the process leaves after the
    bound with the exit code it had; a close that returns lets the process go on."""
    from common.process import CLOSE_TIMEOUT_S

    code = (
        "import threading, sys\n"
        "from common.process import close_bounded\n"
        "class Session:\n"
        "    def close(self):\n"
        f"        threading.Event().wait() if {blocks} else None\n"
        "close_bounded(Session(), 'probe', 3)\n"
        "print('went on', flush=True)\n"
        "sys.exit(0)\n"
    )
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=CLOSE_TIMEOUT_S + 10,
        cwd=Path(__file__).resolve().parents[1],
    )  # fmt: skip
    elapsed = time.monotonic() - t0
    if blocks:
        assert proc.returncode == 3, proc.stderr
        assert "session close blocked" in proc.stderr
        assert "went on" not in proc.stdout
        assert elapsed > CLOSE_TIMEOUT_S - 0.1
    else:
        assert proc.returncode == 0, proc.stderr
        assert "went on" in proc.stdout
