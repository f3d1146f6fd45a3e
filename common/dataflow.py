"""The dataflow of the stack, declared once (DESIGN section 5): every data edge of the graph.

An edge is one producer's stream as one consumer (or a few) reads it. Its lockstep
``delay`` is in ticks: in lockstep the consumer at tick k uses the producer's message of
tick k - delay. The nodes (services/*/node.py) and the one-process loop
(deploy/closed_loop.py) take their delays from here, so a delay is changed in one place.
``delay=None``: the consumer never waits for this edge, it reads the newest message.

``stale``: the consumer's realtime staleness limit, as the path of a field of the
consumer's config (older input is treated as missing). ``qos``: the publisher's preset of
common/runtime/publish.py (``control`` is reliable and blocking in lockstep, express and
dropping in realtime; a recording copy goes ``bulk``, blocking in lockstep).
``recorded``: the producer also puts one message in ``record.every`` on
``tele/{robot}/rec/<key>`` for the recorder. ``via_rec``: the consumer reads that recording
copy instead of the key itself (while ``record.every`` > 0).

Events, Health, the e-stop and the control queryables are the control plane (DESIGN
section 3); they carry no tick data and are not listed. The two UDP edges between the
virtual pilot (a cRIO) and the gateway are: their delays are fixed by the request-reply
protocol (a reply answers the packet of its tick, the pilot feels it at the next tick).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from common.hmi_wire import HapticReply, HmiSample
from common.keys import Keys
from common.messages import (
    ControllerStatus,
    HapticCommand,
    HumanState,
    Message,
    MotorCommand,
    Reference,
    RobotState,
)


@dataclass(frozen=True)
class Edge:
    name: str
    key: str  # the attribute of common.keys.Keys (Zenoh); "" for UDP
    message: type[Message] | type[HmiSample] | type[HapticReply]
    producer: str  # a service of common.keys.SERVICES
    consumers: tuple[str, ...]
    delay: int | None  # lockstep: the consumer at tick k uses the message of tick k - delay
    qos: str = "control"  # the producer's preset; "" for UDP
    stale: str | None = None  # the consumer config's field of its realtime staleness limit
    recorded: bool = False
    via_rec: bool = False
    transport: Literal["zenoh", "udp"] = "zenoh"

    def key_expr(self, keys: Keys, record_every: int = 1) -> str:
        """The key the consumer subscribes to."""
        key = getattr(keys, self.key)
        return keys.rec(key) if self.via_rec and record_every > 0 else key


_TABLE = (
    # -- human side -----------------------------------------------------------------------
    Edge("crio_sample", "", HmiSample, "pilot", ("hmi_gateway",), 0, qos="",
         transport="udp"),
    Edge("human_state", "human_state", HumanState, "hmi_gateway", ("reference",), 0,
         stale="standstill.stale_timeout_s", recorded=True),
    Edge("haptic", "haptic", HapticCommand, "reference", ("hmi_gateway",), 0,
         stale="haptic.stale_s", recorded=True),
    Edge("haptic_reply", "", HapticReply, "hmi_gateway", ("pilot",), 1, qos="",
         transport="udp"),
    Edge("haptic_sent", "haptic_sent", HapticCommand, "hmi_gateway", ("recorder",), None,
         qos="bulk", via_rec=True),
    # -- robot side -----------------------------------------------------------------------
    Edge("reference", "reference", Reference, "reference", ("controller",), 1,
         stale="timing.stale_s", recorded=True),
    Edge("robot_state", "robot_state", RobotState, "sim", ("controller",), 0,
         stale="node.state_timeout_s", recorded=True),
    Edge("motor_command", "motor_command", MotorCommand, "controller", ("sim",), 0,
         stale="sim.stale_command_s", recorded=True),
    Edge("controller_status", "controller_status", ControllerStatus, "controller", (),
         None, qos="bulk", recorded=True),
    # -- the robot as the human side sees it ------------------------------------------------
    Edge("robot_state_to_reference", "robot_state", RobotState, "sim", ("reference",), 1,
         stale="standstill.stale_timeout_s"),
    # the pilot's eyes: the newest recording copy at or before tick k - delay
    Edge("robot_view", "robot_state", RobotState, "sim", ("pilot",), 2, qos="bulk",
         via_rec=True),
    # the gateway's watch of the robot's staleness (the haptic force ramps to zero)
    Edge("robot_watch", "robot_state", RobotState, "sim", ("hmi_gateway",), None,
         qos="bulk", stale="haptic.stale_s", via_rec=True),
)  # fmt: skip

EDGES: dict[str, Edge] = {e.name: e for e in _TABLE}

# The order one thread runs the stages (service, stage index) of a lockstep tick in
# (common/runtime/one_thread.py): each after the producers of its delay-0 inputs.
LOCKSTEP_ORDER: tuple[tuple[str, int], ...] = (
    ("sim", 0),  # RobotState(k)
    ("pilot", 0),  # the cRIO packet of k (RobotState(k-2) seen, the reply to k-1 felt)
    ("hmi_gateway", 0),  # HumanState(k)
    ("reference", 0),  # Reference(k), HapticCommand(k) (RobotState(k-1))
    ("hmi_gateway", 1),  # the reply to packet k
    ("controller", 0),  # MotorCommand(k) (RobotState(k), Reference(k-1))
    ("sim", 1),  # the physics step to k + 1
)


def delay(name: str) -> int:
    """The lockstep delay of edge ``name`` (one the consumer waits for)."""
    d = EDGES[name].delay
    if d is None:
        raise ValueError(f"edge {name!r} has no lockstep delay (its consumer reads the newest)")
    return d
