"""ScriptedReferenceNode: the scripted H-LIP reference (scripted.py) published over Zenoh.

Stands in for the reference service when there is no pilot: lockstep, Reference(k) is made
from RobotState(k-1) (DESIGN section 5); realtime, from the newest RobotState each period.
Run: ``python -m services.controller.scripted_node [--set walk=true --set profile=...]``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any

from common.config import ServiceConfig
from common.dataflow import delay
from common.messages import RobotState
from common.runtime.inputs import LockstepTimeout
from common.runtime.node import Node
from common.runtime.pacing import Pacer
from services.controller.scripted import ScriptedConfig, ScriptedReference

# Lockstep delays of this node's inputs (ticks), declared once in common/dataflow.py
ROBOT_DELAY = delay("robot_state_to_reference")


@dataclass
class ScriptedRefSettings:
    walk: bool = True
    lateral_gain: float = 1.0
    # speed profile as [[t, v], ...] from the first step
    profile: list[list[float]] = field(default_factory=lambda: [[0.0, 0.0]])


@dataclass
class ScriptedRefConfig(ServiceConfig):
    scripted: ScriptedRefSettings = field(default_factory=ScriptedRefSettings)

    def scripted_config(self) -> ScriptedConfig:
        return ScriptedConfig(
            t_ssp=self.gait.t_ssp,
            t_dsp=self.gait.t_dsp,
            z_cl=self.gait.z_cl,
            lip_height=self.robot_model.lip_height,
            g=self.g,
            mass=self.robot_model.mass,
            step_width=self.robot_model.foot_width,
            lateral_gain=self.scripted.lateral_gain,
            walk=self.scripted.walk,
            profile=[(float(t), float(v)) for t, v in self.scripted.profile],
        )


class ScriptedReferenceNode(Node):
    SERVICE = "reference"  # it plays the reference service's part (same keys, same health)

    def __init__(self, cfg: ScriptedRefConfig, session: Any = None, bus=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: ScriptedRefConfig = cfg
        self.ref_pub = self.publisher(self.keys.reference, qos="control")
        if self.lockstep:
            self.state_in = self.lockstep_input(self.keys.robot_state, RobotState)
        else:
            self.state_in = self.latest_input(self.keys.robot_state, RobotState)
        self.core: ScriptedReference | None = None

    def loop(self) -> None:
        self.set_state("active")
        # the first RobotState (tick 0) initialises the script (feet, CoM)
        while self.core is None and not self.stopping.is_set():
            self.process_control()
            if self.lockstep:
                try:
                    first = self.state_in.wait_for(0)
                except LockstepTimeout:
                    continue
            else:
                first = self.state_in.wait(0.1)
            if first is not None:
                self.core = ScriptedReference(self.cfg.scripted_config(), first)
                self._publish(0, None)
        if self.lockstep:
            tick = 1
            while not self.stopping.is_set():
                self.process_control()
                try:
                    want = tick - ROBOT_DELAY
                    prev = self.state_in.wait_for(want) if want > 0 else first
                except LockstepTimeout:
                    continue
                self._publish(tick, prev)
                tick += 1
        else:
            pacer = Pacer(self.cfg.timing.dt)
            tick = 1
            while not self.stopping.is_set():
                self.process_control()
                pacer.wait()
                self._publish(tick, self.state_in.latest)
                tick += 1

    def _publish(self, tick: int, prev: RobotState | None) -> None:
        assert self.core is not None
        t0 = time.perf_counter()
        ref = self.core.step(tick, prev)
        self.ref_pub.put(ref.replace(seq=self.ref_pub.next_seq()))
        self.record_tick(time.perf_counter() - t0)

    def handle_control(self, op: str, args: dict) -> dict:
        if op != "info":
            raise ValueError(f"unknown op {op!r}; allowed: info, status")
        core = self.core
        return {
            "mode": core.mode if core else "waiting",
            "step_index": core.step_index if core else 0,
        }


if __name__ == "__main__":
    sys.exit(ScriptedReferenceNode.main(ScriptedRefConfig))
