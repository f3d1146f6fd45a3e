"""The control plane's messages: events that happen once, and each service's health."""

from __future__ import annotations

from dataclasses import field
from typing import ClassVar

from common.messages.codec import Message
from common.messages.layout import message_type


@message_type
class Event(Message):
    """Something that happened once: kind in EVENT_KINDS, payload of plain values."""

    KIND: ClassVar[str] = "Event"

    kind: str = "info"
    source: str = ""
    payload: dict = field(default_factory=dict)


@message_type
class Health(Message):
    KIND: ClassVar[str] = "Health"

    service: str = ""
    state: str = "starting"  # HEALTH_STATES
    loop_rate_hz: float = 0.0
    tick_p50_us: float = 0.0
    tick_p99_us: float = 0.0
    counters: dict = field(default_factory=dict)  # received, dropped, rejected, late, ...


HEALTH_STATES = ("starting", "ready", "active", "degraded", "faulted", "stopping")
EVENT_KINDS = (
    "step_start",
    "touchdown",
    "fall",
    "push",
    "estop",
    "mode",
    "fault",
    "recovered",
    "hmi_lost",
    "hmi_recovered",
    "pilot_stale",
    "pilot_resumed",
    "reset",
    "info",
    "scenario",
    "engage",
)
