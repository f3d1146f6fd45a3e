"""The processes of one stack: start each in its own session, watch them, stop them in
order (the launcher's `run` and `up`, and tests that start services by hand)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from deploy import placement as placement_mod
from deploy.compose import ServiceSpec

ROOT = Path(__file__).resolve().parents[1]
# Stop order: the human side and the controllers first, the recorder after them so it
# keeps the last events, the router last.
STOP_WAVES = (
    (
        "pilot",
        "hmi_gateway",
        "reference",
        "controller",
        "sim",
        "hmi_side",
        "robot_side",
        "stack",
        "viewer",
    ),
    ("recorder",),
    ("router",),
)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_tcp(host: str, port: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with contextlib.suppress(OSError), socket.create_connection((host, port), timeout=0.2):
            return True
        time.sleep(0.05)
    return False


class StartError(RuntimeError):
    """The stack did not come up: a service died while starting, or a token never came."""


@dataclass
class Proc:
    spec: ServiceSpec
    popen: subprocess.Popen
    log_path: Path
    log: IO[bytes]
    returncode: int | None = None
    expected_exit: bool = False
    stop_s: float | None = None  # s from its SIGTERM to its exit (None: it had exited)


@dataclass
class Stack:
    """Processes of one stack, each in its own session (Ctrl-C reaches only the launcher)."""

    env: Mapping[str, str]
    log_dir: Path
    procs: dict[str, Proc] = field(default_factory=dict)
    # The services stop (SIGTERM) when this process dies, even by SIGKILL; `up` leaves
    # its stack running on purpose and turns this off.
    bound_to_launcher: bool = True

    def start(self, spec: ServiceSpec) -> Proc:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{spec.name}.log"
        log = log_path.open("wb")
        env = {k: v for k, v in os.environ.items() if not k.startswith("TL_")}
        env.update(spec.environment)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
        env.setdefault("PYTHONUNBUFFERED", "1")
        if self.bound_to_launcher:
            from common.process import PARENT_PID_ENV

            env[PARENT_PID_ENV] = str(os.getpid())
        popen = subprocess.Popen(
            list(spec.argv),
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        proc = Proc(spec, popen, log_path, log)
        self.procs[spec.name] = proc
        return proc

    def dead(self) -> list[str]:
        """Services that exited when nobody asked them to."""
        out = []
        for name, p in self.procs.items():
            if p.returncode is None and p.popen.poll() is not None:
                p.returncode = p.popen.returncode
                if not p.expected_exit:
                    out.append(name)
        return out

    def cpu_seconds(self) -> dict[str, float]:
        """User + system CPU time of each running process so far (Linux /proc)."""
        out = {}
        tick = os.sysconf("SC_CLK_TCK")
        for name, p in self.procs.items():
            try:
                fields = Path(f"/proc/{p.popen.pid}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            out[name] = (int(fields[11]) + int(fields[12])) / tick
        return out

    def stop(self, grace: float = 5.0) -> dict[str, int]:
        """SIGTERM in waves; SIGKILL what is still there after ``grace``. Returns exit codes."""
        names = list(self.procs)
        waves = [[n for n in wave if n in self.procs] for wave in STOP_WAVES]
        waves.append([n for n in names if not any(n in w for w in STOP_WAVES)])
        for wave in waves:
            running = [self.procs[n] for n in wave if self.procs[n].popen.poll() is None]
            for p in running:
                p.expected_exit = True
                with contextlib.suppress(ProcessLookupError):
                    p.popen.send_signal(signal.SIGTERM)
            t_term = time.monotonic()
            waiting = list(running)
            while waiting and time.monotonic() - t_term < grace:
                time.sleep(0.01)
                for p in [p for p in waiting if p.popen.poll() is not None]:
                    p.stop_s = time.monotonic() - t_term
                    waiting.remove(p)
            for p in waiting:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, signal.SIGKILL)
                p.popen.wait(2.0)
                with contextlib.suppress(OSError, ValueError):
                    p.log.write(f"launcher: still running {grace:.1f} s after its SIGTERM; "
                                "SIGKILLed\n".encode())  # fmt: skip
                p.stop_s = time.monotonic() - t_term
        codes = {}
        for name, p in self.procs.items():
            p.returncode = p.popen.returncode
            codes[name] = p.returncode
            p.log.close()
        return codes

    def stop_times(self) -> dict[str, float]:
        """s each service took from its SIGTERM to its exit, for those ``stop`` signalled."""
        return {n: p.stop_s for n, p in self.procs.items() if p.stop_s is not None}

    def log_tail(self, name: str, lines: int = 15) -> str:
        p = self.procs[name]
        p.log.flush()
        text = p.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


def wait_for_liveliness(
    stack: Stack,
    watch: Any,
    wanted: set[str],
    timeout: float,
    stop: threading.Event | None = None,
    poll_s: float = 0.05,
) -> None:
    """Return once every service in ``wanted`` has its liveliness token (``watch.update()``
    gives the set alive now). Raises StartError when one of the stack's processes exits
    first (with its log tail), at ``timeout`` (naming the missing), or when ``stop`` is set.
    Used by `run` and `up` alike."""
    end = time.monotonic() + timeout
    while True:
        dead = stack.dead()  # first: a token can outlive its process for a moment
        if dead:
            name = dead[0]
            code = stack.procs[name].returncode
            raise StartError(
                f"{placement_mod.describe(stack.procs[name].spec)} exited (code {code}) while "
                "starting; the end of "
                f"{stack.procs[name].log_path}:\n{stack.log_tail(name)}"
            )
        if wanted <= watch.update():
            return
        if stop is not None and stop.is_set():
            raise StartError("interrupted while starting")
        if time.monotonic() > end:
            missing = sorted(wanted - watch.alive)
            raise StartError(f"no liveliness from {missing} within {timeout:.0f} s")
        time.sleep(poll_s)


def stack_priority(specs: Sequence[ServiceSpec]) -> int:
    """The recorder's ``timing.rt_priority`` in compose.yaml (0 if it sets none; the last
    one counts, as in the loader)."""
    priority = 0
    for spec in specs:
        if spec.name == "recorder":
            for arg in spec.argv:
                if arg.startswith("timing.rt_priority="):
                    priority = int(arg.split("=", 1)[1])
    return priority
