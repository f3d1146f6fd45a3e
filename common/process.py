"""The process a node (or several: a placement) runs in: CPU placement, scheduling, signals.

``run_process`` is what ``python -m services.<name>`` runs (one member) and what
``python -m deploy.group`` runs for a placement that puts several services in one process
(docs/architecture.md, "Placements"). With several members the nodes share one Zenoh
session and one LocalBus, each still a node of its own (token, queryable, keys), on a loop
thread of its own; the process ends when any loop ends, or on SIGTERM/SIGINT.
"""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import logging
import os
import signal
import struct
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

from common import config as config_mod
from common.config import ServiceConfig
from common.local_bus import LocalBus
from common.toml_writer import dumps_toml

log = logging.getLogger("telelocomotion.process")

LOOP_JOIN_S = 1.5  # s a stopped node's loop gets to return before the process leaves
# s a session's close may take before the process leaves without it: zenoh's close can
# block (a router's with the lowlatency transport, eclipse-zenoh/zenoh#1267; seen once
# here in CI, the router SIGKILLed 5 s after its SIGTERM with every peer already gone)
CLOSE_TIMEOUT_S = 2.0
# s from the start of a stop to the process's end, whatever holds it: a hang that keeps the
# GIL (where neither the join nor the close bound can run) or one in interpreter shutdown.
# Below the launcher's 5 s stop grace, so the log gets every thread's traceback and the
# process ends with code 1 instead of a bare SIGKILL (seen once in CI: the recorder, -9).
EXIT_WATCHDOG_S = 4.0


@dataclass
class Member:
    """One service of a process: its node class, its config class, its arguments."""

    node_cls: Any  # a common.runtime.node.Node subclass
    cfg_cls: type[ServiceConfig]
    argv: list[str]

    @property
    def service(self) -> str:
        return self.node_cls.SERVICE


def run_process(members: Sequence[Member]) -> int:
    """Parse and validate every member's config, set the process up, run the nodes until
    one loop ends or a signal comes, then stop them all and leave the process (``leave``).
    Returns only the exit code of a process whose nodes never ran (a config error,
    ``--print-config``)."""
    from common.runtime.service import load_service_config, service_argparser
    from common.runtime.session import open_session

    name = "+".join(m.service for m in members)
    parsed = [service_argparser(m.service).parse_args(m.argv) for m in members]
    logging.basicConfig(
        level=parsed[0].log_level.upper(),
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
    )
    cfgs = []
    for m, args in zip(members, parsed, strict=True):
        try:
            cfgs.append(load_service_config(m.cfg_cls, args))
        except config_mod.ConfigError as exc:
            print(f"{m.service}: config error: {exc}", file=sys.stderr)
            return 2
    if any(args.print_config for args in parsed):
        for m, cfg in zip(members, cfgs, strict=True):
            sys.stdout.write(
                dumps_toml(config_mod.to_dict(cfg), header=f"resolved config of {m.service}")
            )
        return 0
    timing = cfgs[0].timing  # one process, one placement and policy: the first member's
    for m, cfg in zip(members[1:], cfgs[1:], strict=True):
        if (cfg.timing.cpus, cfg.timing.rt_priority) != (timing.cpus, timing.rt_priority):
            log.warning("%s: timing.cpus/rt_priority of %s apply to the whole process",
                        m.service, members[0].service)  # fmt: skip
    # Before any thread exists, so that all (Zenoh's too) inherit placement and policy.
    pin_cpus(timing.cpus, name)
    try:
        set_rt_priority(timing.rt_priority, name)
        hold_cpu_dma_latency(timing.cpu_dma_latency_us, name)
    except ValueError as exc:
        print(f"{name}: config error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    stop_with_parent()  # after the handler: the launcher's death is a clean stop
    session = bus = None
    nodes: list[Any] = []
    try:
        if len(members) > 1:
            session, bus = open_session(cfgs[0].zenoh), LocalBus()
        shared = {} if bus is None else {"session": session, "bus": bus}
        for m, cfg in zip(members, cfgs, strict=True):
            nodes.append(m.node_cls(cfg, **shared))
    except Exception as exc:
        print(f"{name}: cannot start: {type(exc).__name__}: {exc}", file=sys.stderr)
        for node in nodes:
            node.close()
        if session is not None:
            session.close()
        return 1
    # What exists now (modules, models, matrices) lives as long as the process: keep it
    # out of the collector's generations so a collection in the loop stays short.
    gc.collect()
    gc.freeze()
    threads = [node.start() for node in nodes]
    # The main thread stays in Python so that signal handlers run promptly.
    while all(t.is_alive() for t in threads) and not stop.is_set():
        stop.wait(0.05)
    arm_exit_watchdog()
    for node in nodes:
        node.stop()
    for t in threads:
        t.join(LOOP_JOIN_S)
    if any(t.is_alive() for t in threads):
        # A loop is stuck where stopping cannot reach it (a blocking put to a peer that
        # never drains, a wedged library call). Interpreter shutdown would join it
        # forever: leave now. The peers see the liveliness token go and fault.
        print(f"{name}: loop did not stop within {LOOP_JOIN_S} s; exiting",
              file=sys.stderr, flush=True)  # fmt: skip
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os._exit(1)
    code = max(node.exit_code for node in nodes)
    if session is not None:
        close_bounded(session, name, code)
    leave(code)


def leave(code: int) -> NoReturn:
    """End the process now, after an orderly teardown: every node closed, its files too.
    Interpreter shutdown has nothing left to do but run native extensions' teardown,
    where a hang (a library's runtime joining a thread that waits for the GIL) is out of
    our hands; so it is skipped."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def arm_exit_watchdog(seconds: float = EXIT_WATCHDOG_S) -> None:
    """End the process in ``seconds`` from now, after writing every thread's traceback to
    stderr. faulthandler's timer is a C thread: it fires even while the GIL is held."""
    faulthandler.dump_traceback_later(seconds, exit=True)


def close_bounded(session: Any, who: str, exit_code: int = 0) -> None:
    """Close a Zenoh session; if the close is still blocked after CLOSE_TIMEOUT_S, leave
    the process now with ``exit_code`` (interpreter shutdown would wait on it)."""
    done = threading.Event()

    def close() -> None:
        with contextlib.suppress(Exception):
            session.close()
        done.set()

    threading.Thread(target=close, name=f"{who}-close", daemon=True).start()
    if not done.wait(CLOSE_TIMEOUT_S):
        print(f"{who}: session close blocked for {CLOSE_TIMEOUT_S} s; exiting without it",
              file=sys.stderr, flush=True)  # fmt: skip
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os._exit(exit_code)


def pin_cpus(cpus: Sequence[int], who: str) -> None:
    """Run this process on ``cpus`` (those that exist here); no-op when empty."""
    if not cpus or not hasattr(os, "sched_setaffinity"):
        return
    allowed = os.sched_getaffinity(0)
    usable = sorted(set(cpus) & allowed)
    if not usable:
        log.warning("%s: timing.cpus %s: none of them is available (have %s); not pinned",
                    who, list(cpus), sorted(allowed))  # fmt: skip
        return
    os.sched_setaffinity(0, usable)


PARENT_PID_ENV = "TL_PARENT_PID"  # set by the launcher for the processes of one run


def stop_with_parent() -> None:
    """SIGTERM this process when the launcher that started it dies, even by SIGKILL.

    Only when the launcher asked (``TL_PARENT_PID``): `telelocomotion up` leaves a stack
    running on purpose. Linux only (PR_SET_PDEATHSIG); elsewhere nothing happens.
    """
    want = os.environ.get(PARENT_PID_ENV)
    if not want or not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0) != 0:
        log.warning("PR_SET_PDEATHSIG failed (errno %d)", ctypes.get_errno())
        return
    if str(os.getppid()) != want:  # the launcher died before the request was made
        os.kill(os.getpid(), signal.SIGTERM)


_PM_QOS_FDS: list[int] = []  # held open for the life of the process: closing ends the request


def set_rt_priority(priority: int, who: str) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread and the threads it creates later.

    Returns whether it was set; 0 keeps the normal policy.
    """
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= 99:
        raise ValueError(
            f"timing.rt_priority = {priority!r}: allowed values: 0 (normal scheduling) "
            "or 1..99 (SCHED_FIFO at that priority)"
        )
    if priority == 0:
        # A process started by a real-time parent (the launcher) inherits its policy.
        if hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.info("%s: timing.rt_priority not applied (%s)", who, getattr(exc, "strerror", exc))
        return False
    return True


@contextlib.contextmanager
def rt_scheduling(priority: int, who: str):
    """The calling thread (and what it starts) at ``priority`` inside; its policy after."""
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    set_rt_priority(priority, who)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, before[0], os.sched_param(before[1]))


def hold_cpu_dma_latency(us: int, who: str, path: str = "/dev/cpu_dma_latency") -> bool:
    """Ask the kernel for at most ``us`` microseconds of CPU wake-up latency (PM QoS).

    The request lasts while the file stays open, so it ends with the process however it
    ends. Returns whether it was made; -1 makes none.
    """
    if us == -1:
        return False
    if us < 0:
        raise ValueError(f"timing.cpu_dma_latency_us = {us}: allowed values: -1 or >= 0")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        log.info("%s: timing.cpu_dma_latency_us not applied (%s: %s)", who, path, exc.strerror)
        return False
    os.write(fd, struct.pack("<i", us))
    _PM_QOS_FDS.append(fd)
    return True
