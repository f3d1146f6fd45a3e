"""ScriptedReferenceNode: the scripted H-LIP reference (core.py) published over Zenoh.

Stands in for the reference service when there is no pilot: lockstep, Reference(k) is made
from RobotState(k-1) (DESIGN section 5); realtime, from the newest RobotState each period.
Run: ``python -m services.scripted_reference [--set walk=true --set profile=...]``.
"""

from __future__ import annotations

from typing import Any

from common.messages import RobotState
from common.runtime.node import Node
from common.runtime.ticks import Output, Retry, Stage, TickPlan
from services.scripted_reference.config import ScriptedRefConfig
from services.scripted_reference.core import ScriptedReference


class ScriptedReferenceNode(Node):
    SERVICE = "reference"  # it plays the reference service's part (same keys, same health)

    def __init__(self, cfg: ScriptedRefConfig, session: Any = None, bus=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: ScriptedRefConfig = cfg
        self.ref_pub = self.output("reference")
        self.robot_port = self.port("robot_state_to_reference")
        self.core: ScriptedReference | None = None

    def tick_plan(self) -> TickPlan:
        return TickPlan([Stage(self._tick, (self.robot_port,), paced=True, outputs=("reference",))])

    def _tick(self, tick: int, prev: RobotState | None, missed: int = 0) -> Output:
        if self.core is None:  # the first RobotState (tick 0) initialises the script
            first = self.robot_port.read(0) if self.lockstep else self.robot_port.inp.wait(0.1)
            if first is None:
                raise Retry
            self.core = ScriptedReference(self.cfg.scripted_config(), first)
            self.tick = tick = 0
            prev = None
        elif not self.lockstep:
            prev = self.robot_port.inp.latest  # realtime: the newest, held
        ref = self.core.step(tick, prev)
        return Output(tick, ref.t, [("reference", ref)])

    def handle_control(self, op: str, args: dict) -> dict:
        if op != "info":
            raise ValueError(f"unknown op {op!r}; allowed: info, status")
        core = self.core
        return {
            "mode": core.mode if core else "waiting",
            "step_index": core.step_index if core else 0,
        }
