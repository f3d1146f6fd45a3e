"""The whole stack in one process, cores only: virtual pilot -> gateway -> reference ->
controller -> sim, in the lockstep order of DESIGN section 5 (no Zenoh, no UDP, no processes).

What each core sees, as in `telelocomotion run` (lockstep, record.every = 10):
- the pilot's cRIO sample of tick k goes through the wire codec into the gateway core, which
  makes HumanState(k) (contact from foot z, with its hysteresis);
- the reference makes Reference(k) and HapticCommand(k) from HumanState(k) and RobotState(k-1);
- the gateway answers packet k with HapticCommand(k) through its safety filter (limits, slew
  rate), and the pilot feels that reply at tick k+1;
- the controller answers RobotState(k) with Reference(k-1); the sim steps on MotorCommand(k);
- the pilot sees the newest recorded RobotState at or before k-2 (one in ten ticks).

``run_scenario`` records a few figures per tick (``Trace``) and the touchdown events so a
test or a study (deploy/matrix.py) can say when and why the robot fell. Each service's config
is the one loader's (defaults <- per-service ``--set`` overrides); no environment is read.
(Moved from tests/closed_loop.py, which re-exports it.)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.config import load
from common.dataflow import delay
from common.messages import Phase
from services.controller.config import ControllerConfig
from services.controller.core import ControllerCore
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.core import GatewayCore
from services.pilot.config import PilotConfig
from services.pilot.node import make_core
from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore
from services.sim.config import SimConfig
from services.sim.core import SimCore

CRIO_ADDR = ("127.0.0.1", 50000)  # the address the gateway's default allow list accepts
# the services of the loop, by the names of `telelocomotion service` (keys of `overrides`)
SERVICES = ("pilot", "hmi_gateway", "reference", "controller", "sim")
# The stack's lockstep delays (common/dataflow.py), which this loop repeats.
VIEW_DELAY = delay("robot_view")
ROBOT_DELAY = delay("robot_state_to_reference")
REFERENCE_DELAY = delay("reference")
# These edges pass their message within the tick here (no history is kept for them).
_SAME_TICK = ("human_state", "haptic", "robot_state", "motor_command")
if any(delay(name) for name in _SAME_TICK):
    raise RuntimeError(f"deploy/closed_loop.py runs {', '.join(_SAME_TICK)} within one tick")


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

    @property
    def final_x(self) -> float:
        return float(self.trace.robot_com[-1][0] - self.x0)

    @property
    def max_x(self) -> float:
        return float(max(c[0] for c in self.trace.robot_com) - self.x0)

    @property
    def min_x(self) -> float:
        return float(min(c[0] for c in self.trace.robot_com) - self.x0)


def run_scenario(
    scenario: str,
    stand_after_s: float = 0.5,
    max_s: float | None = None,
    seed: int | None = None,
    controller: ControllerConfig | None = None,
    reference: ReferenceConfig | None = None,
    overrides: Mapping[str, Sequence[str]] | None = None,
    engage_at_s: float | None = 0.0,
) -> RunResult:
    """Run ``scenario`` until ``stand_after_s`` after its end (the pilot standing), or a fall,
    or ``max_s`` of simulated time (default: the scenario's duration_s + stand_after_s).

    ``engage_at_s``: when the operator engages (0: before the first tick, as the launcher
    does; None: never, the robot stands).

    ``overrides``: per service (SERVICES), ``table.key=value`` strings for the config loader,
    as `--set` takes them (e.g. services.pilot.variety.PilotDraw.overrides()). ``scenario`` and
    ``seed`` (the pilot's) are applied after the pilot's overrides. ``controller`` /
    ``reference`` give a whole config instead (then that service takes no overrides)."""
    over = {name: list(v) for name, v in (overrides or {}).items()}
    unknown = sorted(set(over) - set(SERVICES))
    if unknown:
        raise ValueError(f"overrides for unknown services {unknown}; known: {', '.join(SERVICES)}")
    for name, given in (("controller", controller), ("reference", reference)):
        if given is not None and over.get(name):
            raise ValueError(f"give either a {name} config or {name} overrides, not both")
    pilot_over = [*over.get("pilot", []), f'pilot.scenario="{scenario}"']
    pilot_over += [f"seed={seed}"] if seed is not None else []
    pcfg = load(PilotConfig, overrides=pilot_over, env={})
    pilot = make_core(pcfg)
    gcfg = load(HmiGatewayConfig, overrides=over.get("hmi_gateway", ()), env={})
    gateway = GatewayCore(gcfg)
    codec = gateway.codec  # the pilot speaks the gateway's codec, as in the stack
    if reference is None:
        reference = load(ReferenceConfig, overrides=over.get("reference", ()), env={})
    if controller is None:
        controller = load(ControllerConfig, overrides=over.get("controller", ()), env={})
    ref = ReferenceCore(reference)
    ctl = ControllerCore(controller)
    sim = SimCore(load(SimConfig, overrides=over.get("sim", ()), env={}))
    engage_tick = None if engage_at_s is None else round(engage_at_s / pcfg.timing.dt)
    dt = pcfg.timing.dt
    every = max(1, pcfg.record.every)
    if max_s is None:
        max_s = pilot.scenario.duration_s + stand_after_s
    n_ticks = round(max_s / dt)

    trace = Trace()
    events: list[dict[str, Any]] = []
    states: list = []
    refs: list = []  # Reference(k) of every tick (None: standby)
    force = np.zeros(2)  # the reply to the previous packet
    done_t: float | None = None
    x0 = float(sim.state().com_pos[0])
    for k in range(n_ticks):
        robot = sim.state()
        states.append(robot)
        # -- human side: pilot -> wire -> gateway -> reference -> gateway reply -----------
        j = k - VIEW_DELAY
        seen = states[j - j % every] if j >= 0 else None
        if seen is None:
            out = pilot.step(k, force, None, None)
        else:
            out = pilot.step(k, force, float(seen.com_pos[0]), float(seen.com_vel[0]))
        verdict = gateway.on_datagram(codec.encode_state(out.sample), CRIO_ADDR, k * dt)
        human = verdict.human
        # in the stack a rejected packet publishes no HumanState and lockstep stops on it
        assert human is not None, (
            f"tick {k}: the gateway rejected the pilot's packet: {verdict.reason}"
        )
        j = k - ROBOT_DELAY
        robot_prev = states[j] if j >= 0 else None
        if k == engage_tick:  # the operator's engage (the launcher's: before tick 0)
            ref.engage()
        ro = ref.step(human, robot_prev, k, k * dt)
        _events(events, "reference", k, ro.events)
        gateway.set_command(ro.haptic, ro.haptic.tick * dt)
        if robot_prev is not None:  # its copy of the robot: the newest recorded at or before j
            gateway.set_robot_time((j - j % every) * dt)
        force = codec.decode_haptic(gateway.reply(k * dt, human)).force.copy()
        # -- robot side: controller answers RobotState(k) with Reference(k-1) ------------
        refs.append(ro.reference)
        j = k - REFERENCE_DELAY
        ref_used = refs[j] if j >= 0 else None
        cmd, status, ctl_events = ctl.step(robot, ref_used, k)
        _events(events, "controller", k, ctl_events)
        _record(trace, k * dt, robot, ref_used, status, ctl, out.sample, force)
        sim.step(cmd)
        if pilot.done and done_t is None:
            done_t = k * dt
        if sim.fallen or ctl.faulted:
            reason = sim.fall_reason if sim.fallen else ctl.fault_reason
            return RunResult(True, k * dt, reason, done_t, x0, trace, dt, events)
        if done_t is not None and k * dt >= done_t + stand_after_s:
            break
    return RunResult(False, None, "", done_t, x0, trace, dt, events)


_KEPT_EVENTS = ("touchdown", "step_start", "fall", "fault", "engage")


def _events(out: list[dict[str, Any]], source: str, tick: int, events) -> None:
    for kind, payload in events or ():
        if kind in _KEPT_EVENTS:
            out.append({"kind": kind, "source": source, "tick": tick, "payload": dict(payload)})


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
