"""The whole stack in one process and one thread: the services' own nodes, lockstep.

The placement of the runtime (common/runtime/one_thread.py) that runs every node of the
stack on one thread: the pilot, gateway, reference, controller and sim nodes with their
ports, stages and Outputs as in `telelocomotion run`, sharing one Zenoh session and a
LocalBus that nothing leaves (no encoding, no Zenoh put), the pilot and the gateway on
real UDP over the loopback. The stages of a tick run in common/dataflow.py's
LOCKSTEP_ORDER, so no input is waited for. What each node sees is what it sees in the
stack (lockstep, record.every = 10), so a seed gives the MotorCommands of a
`telelocomotion run` (tests/test_placement.py).

``run_scenario`` records a few figures per tick (``Trace``) and the reference's and the
controller's touchdown, step, fall, fault and engage Events, so a test or a study
(deploy/matrix.py) can say when and why the robot fell. Each service's config is the one
loader's (defaults <- per-service ``--set`` overrides); no environment is read.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.config import ZenohConfig, load
from common.dataflow import LOCKSTEP_ORDER
from common.local_bus import LocalBus
from common.messages import ControllerStatus, Event, MotorCommand, Phase
from common.runtime.datagrams import socket_pair
from common.runtime.one_thread import OneThread
from common.runtime.session import open_session
from services.controller.config import ControllerConfig
from services.controller.node import ControllerNode
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.node import HmiGatewayNode
from services.pilot.config import PilotConfig
from services.pilot.node import PilotNode
from services.reference.config import ReferenceConfig
from services.reference.node import ReferenceNode
from services.sim.config import SimConfig
from services.sim.node import SimNode

# the services of the loop, by the names of `telelocomotion service` (keys of `overrides`)
SERVICES = ("pilot", "hmi_gateway", "reference", "controller", "sim")
# every node of the loop on this process alone: no endpoint, no router
_ALONE = ZenohConfig(connect=[], listen=[])
# the addresses of the pilot's and the gateway's ends of their in-process datagram pair:
# the cRIO's is one the gateway's default allow list accepts
CRIO_ADDR = ("127.0.0.1", 50000)
GATEWAY_ADDR = ("127.0.0.1", 54003)


@dataclass
class Trace:
    """Per tick (rows): what the run did. Wrenches are ControllerStatus's."""

    t: list[float] = field(default_factory=list)
    robot_com: list[np.ndarray] = field(default_factory=list)  # (3,) world
    robot_vel: list[np.ndarray] = field(default_factory=list)  # (3,)
    ref_com: list[np.ndarray] = field(default_factory=list)  # (3,) the Reference the robot used
    ref_vel: list[np.ndarray] = field(default_factory=list)
    feet_y: list[tuple[float, float]] = field(default_factory=list)  # robot feet, world y
    feet: list[np.ndarray] = field(default_factory=list)  # (2, 3) robot foot centres, world
    wrench_desired: list[np.ndarray] = field(default_factory=list)  # (6,)
    wrench_achieved: list[np.ndarray] = field(default_factory=list)
    ctl_state: list[str] = field(default_factory=list)
    ref_phase: list[int] = field(default_factory=list)
    ref_foothold: list[np.ndarray] = field(default_factory=list)  # (2,) world x, y
    ref_hwr: list[np.ndarray] = field(default_factory=list)  # (2,) HWR x, xd (pilot scale)
    pilot_y: list[float] = field(default_factory=list)
    haptic: list[np.ndarray] = field(default_factory=list)  # (2,) force felt by the pilot
    torso_rpy: list[np.ndarray] = field(default_factory=list)  # (3,) the controller's estimate
    foot_fz: list[tuple[float, float]] = field(default_factory=list)  # measured, per foot [N]

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


@dataclass
class RunResult:
    fell: bool
    fall_t: float | None
    fall_reason: str
    done_t: float | None  # when the scenario's last segment ended (None: it did not)
    x0: float  # robot CoM x at the start
    trace: Trace
    dt: float = 0.001
    # touchdowns and falls as the stack's Events: {"kind", "source", "tick", "payload"}
    events: list[dict[str, Any]] = field(default_factory=list)
    commands: dict[int, list[float]] | None = None  # MotorCommand torques by tick (if kept)

    @property
    def final_x(self) -> float:
        return float(self.trace.robot_com[-1][0] - self.x0)

    @property
    def max_x(self) -> float:
        return float(max(c[0] for c in self.trace.robot_com) - self.x0)

    @property
    def min_x(self) -> float:
        return float(min(c[0] for c in self.trace.robot_com) - self.x0)


@contextlib.contextmanager
def loop_nodes(
    scenario: str,
    seed: int | None = None,
    controller: ControllerConfig | None = None,
    reference: ReferenceConfig | None = None,
    overrides: Mapping[str, Sequence[str]] | None = None,
) -> Iterator[dict[str, Any]]:
    """The nodes of the loop (by service), on one session and an alone LocalBus, closed
    on exit. ``overrides`` etc. as ``run_scenario`` takes them."""
    over = {name: list(v) for name, v in (overrides or {}).items()}
    unknown = sorted(set(over) - set(SERVICES))
    if unknown:
        raise ValueError(f"overrides for unknown services {unknown}; known: {', '.join(SERVICES)}")
    for name, given in (("controller", controller), ("reference", reference)):
        if given is not None and over.get(name):
            raise ValueError(f"give either a {name} config or {name} overrides, not both")
    alone = [f"zenoh.connect={[]}", f"zenoh.listen={[]}", 'timing.mode="lockstep"']
    gcfg = load(HmiGatewayConfig, overrides=[*over.get("hmi_gateway", ()), *alone], env={})
    if reference is None:
        reference = load(ReferenceConfig, overrides=[*over.get("reference", ()), *alone], env={})
    if controller is None:
        controller = load(ControllerConfig, overrides=[*over.get("controller", ()), *alone],
                          env={})  # fmt: skip
    scfg = load(SimConfig, overrides=[*over.get("sim", ()), *alone], env={})
    to_gateway = [f'udp.gateway_host="{GATEWAY_ADDR[0]}"', f"udp.gateway_port={GATEWAY_ADDR[1]}"]
    pilot_over = [*over.get("pilot", []), *alone, f'pilot.scenario="{scenario}"', *to_gateway]
    pilot_over += [f"seed={seed}"] if seed is not None else []
    pcfg = load(PilotConfig, overrides=pilot_over, env={})
    bus = LocalBus(alone=True)
    crio, hmi = socket_pair(CRIO_ADDR, GATEWAY_ADDR)
    with open_session(_ALONE) as session, contextlib.ExitStack() as stack:
        nodes = {}
        for node in (SimNode(scfg, session, bus), ControllerNode(controller, session, bus),
                     ReferenceNode(reference, session, bus),
                     HmiGatewayNode(gcfg, session, bus, hmi),
                     PilotNode(pcfg, session, bus, crio)):  # fmt: skip
            stack.callback(node.close)
            nodes[node.SERVICE] = node
        nodes["bus"] = bus
        yield nodes


def run_scenario(
    scenario: str,
    stand_after_s: float = 0.5,
    max_s: float | None = None,
    seed: int | None = None,
    controller: ControllerConfig | None = None,
    reference: ReferenceConfig | None = None,
    overrides: Mapping[str, Sequence[str]] | None = None,
    engage_at_s: float | None = 0.0,
    keep_commands: bool = False,
) -> RunResult:
    """Run ``scenario`` until ``stand_after_s`` after its end (the pilot standing), or a fall,
    or ``max_s`` of simulated time (default: the scenario's duration_s + stand_after_s).

    ``engage_at_s``: when the operator engages (0: before the first tick, as the launcher
    does; None: never, the robot stands).

    ``overrides``: per service (SERVICES), ``table.key=value`` strings for the config loader,
    as `--set` takes them (e.g. services.pilot.variety.PilotDraw.overrides()). ``scenario`` and
    ``seed`` (the pilot's) are applied after the pilot's overrides. ``controller`` /
    ``reference`` give a whole config instead (then that service takes no overrides).
    ``keep_commands``: RunResult.commands gets every MotorCommand's torques by tick."""
    with loop_nodes(scenario, seed, controller, reference, overrides) as nodes:
        sim, ctl, ref = nodes["sim"], nodes["controller"], nodes["reference"]
        gateway, pilot = nodes["hmi_gateway"], nodes["pilot"]
        dt = sim.cfg.timing.dt
        keys = sim.keys
        taps = Taps(nodes["bus"], keys.controller_status, keys.events,
                    keys.motor_command if keep_commands else None)  # fmt: skip
        if engage_at_s is not None:  # the operator's engage (the launcher's: before tick 0)
            ref.handle_control("engage", {"at_tick": round(engage_at_s / dt)})
        loop = OneThread({n: nodes[n] for n in SERVICES}, LOCKSTEP_ORDER)
        if max_s is None:
            max_s = pilot.core.scenario.duration_s + stand_after_s
        trace = Trace()
        done_t: float | None = None
        x0 = float(sim.core.state().com_pos[0])
        result = RunResult(False, None, "", None, x0, trace, dt, taps.events, taps.commands)
        for k in range(round(max_s / dt)):
            loop.tick()
            robot = ctl.state_port.value  # RobotState(k), as the controller answered it
            force = gateway.core.codec.decode_haptic(gateway.core.last_reply).force
            _record(trace, k * dt, robot, ctl._ref, taps.status, ctl.core, pilot.last_sample,
                    force)  # fmt: skip
            if pilot.core.done and done_t is None:
                result.done_t = done_t = k * dt
            if sim.core.fallen or ctl.core.faulted:
                result.fell, result.fall_t = True, k * dt
                result.fall_reason = (
                    sim.core.fall_reason if sim.core.fallen else ctl.core.fault_reason
                )
                return result
            if done_t is not None and k * dt >= done_t + stand_after_s:
                break
        return result


_KEPT_EVENTS = ("touchdown", "step_start", "fall", "fault", "engage")


class Taps:
    """What the loop records from the LocalBus: the newest ControllerStatus (its tap makes
    the controller build one every tick) and the kept Events."""

    def __init__(
        self, bus: LocalBus, status_key: str, events_key: str, commands_key: str | None
    ) -> None:
        self.status: ControllerStatus | None = None
        self.events: list[dict[str, Any]] = []
        self.commands: dict[int, list[float]] | None = None
        bus.register(_Tap(status_key, self._take_status))
        bus.register(_Tap(events_key, self._take_event))
        if commands_key is not None:
            self.commands = {}
            bus.register(_Tap(commands_key, self._take_command))

    def _take_command(self, cmd: MotorCommand) -> None:
        self.commands[cmd.tick] = cmd.torque.tolist()  # type: ignore[index]

    def _take_status(self, msg: ControllerStatus) -> None:
        self.status = msg

    def _take_event(self, ev: Event) -> None:
        if ev.kind in _KEPT_EVENTS and ev.source in ("reference", "controller"):
            self.events.append({"kind": ev.kind, "source": ev.source, "tick": ev.tick,
                                "payload": dict(ev.payload)})  # fmt: skip


class _Tap:
    def __init__(self, key: str, take: Any) -> None:
        self.key = key
        self.deliver = take


def _record(trace: Trace, t, robot, ref, status, ctl, sample, force) -> None:
    trace.t.append(t)
    trace.robot_com.append(robot.com_pos.copy())
    trace.robot_vel.append(robot.com_vel.copy())
    if ref is not None:
        trace.ref_com.append(np.asarray(ref.com_pos, dtype=float).copy())
        trace.ref_vel.append(np.asarray(ref.com_vel, dtype=float).copy())
        trace.ref_phase.append(int(ref.phase))
        trace.ref_foothold.append(np.asarray(ref.foothold, dtype=float).copy())
        trace.ref_hwr.append(np.asarray(ref.hwr_state, dtype=float).copy())
    else:
        trace.ref_com.append(robot.com_pos.copy())
        trace.ref_vel.append(np.zeros(3))
        trace.ref_phase.append(int(Phase.DSP))
        trace.ref_foothold.append(robot.com_pos[:2].copy())
        trace.ref_hwr.append(np.zeros(2))
    trace.feet_y.append((float(robot.foot_pos[0, 1]), float(robot.foot_pos[1, 1])))
    trace.feet.append(robot.foot_pos.copy())
    if status is not None and status.wrench_desired is not None:
        trace.wrench_desired.append(np.asarray(status.wrench_desired, dtype=float).copy())
        trace.wrench_achieved.append(np.asarray(status.wrench_achieved, dtype=float).copy())
    else:
        trace.wrench_desired.append(np.zeros(6))
        trace.wrench_achieved.append(np.zeros(6))
    trace.ctl_state.append(ctl.sm.state)
    trace.pilot_y.append(float(sample.com_pos[1]))
    trace.haptic.append(np.asarray(force, dtype=float).copy())
    trace.torso_rpy.append(ctl.kin.rpy.copy())
    fz = robot.contact_force[:, 2]
    trace.foot_fz.append((float(fz[0] + fz[1]), float(fz[2] + fz[3])))


def dcm_error_rms(res: RunResult, omega: float, h: float = 0.58) -> tuple[float, float]:
    """Normalised DCM error RMS, robot vs its Reference, sagittal and frontal."""
    a = res.trace.arrays()
    xi_r = a["robot_com"][:, :2] + a["robot_vel"][:, :2] / omega
    xi_d = a["ref_com"][:, :2] + a["ref_vel"][:, :2] / omega
    e = (xi_r - xi_d) / h
    return tuple(float(v) for v in np.sqrt(np.mean(e**2, axis=0)))
