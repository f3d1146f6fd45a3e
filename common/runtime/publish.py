"""Publishers: the QoS presets of DESIGN section 3 and a publisher with a recording copy."""

from __future__ import annotations

import time
from typing import Any, Literal

import zenoh

from common.local_bus import LocalBus
from common.messages import Message

QoS = Literal["control", "event", "bulk", "estop"]

# QoS presets of DESIGN section 3.
_QOS: dict[str, dict[str, Any]] = {
    "control": {
        "priority": zenoh.Priority.REAL_TIME,
        "express": True,
        "congestion_control": zenoh.CongestionControl.DROP,
    },
    "event": {
        "reliability": zenoh.Reliability.RELIABLE,
        "congestion_control": zenoh.CongestionControl.BLOCK,
    },
    "bulk": {"priority": zenoh.Priority.DATA_LOW},
}
# The e-stop (tele/{robot}/estop): never dropped, ahead of every other traffic.
_QOS["estop"] = {
    "priority": zenoh.Priority.REAL_TIME,
    "express": True,
    "reliability": zenoh.Reliability.RELIABLE,
    "congestion_control": zenoh.CongestionControl.BLOCK,
}
# Recording copies in lockstep are data too (the pilot's and the gateway's view of the
# robot, and the report): blocking like the control traffic, at low priority.
_QOS["record_lockstep"] = {
    **_QOS["bulk"],
    "congestion_control": zenoh.CongestionControl.BLOCK,
}
# Lockstep cannot lose a message (a consumer would wait for it until its timeout), and it
# has at most a few messages in flight per edge, so its control traffic blocks instead of
# dropping: zenoh's DROP discards a sample when the transmit queue stays busy for ~1 ms,
# which happens on a loaded 2-core machine (seen as lost ticks in the first full runs).
_QOS["control_lockstep"] = {
    **_QOS["control"],
    "congestion_control": zenoh.CongestionControl.BLOCK,
    "reliability": zenoh.Reliability.RELIABLE,
}


class Publisher:
    """A declared publisher of messages with a per-publisher sequence counter.

    ``only_when_matched``: skip the encode and the put while no subscriber matches the key
    (Zenoh's matching status), for streams nobody may be listening to (ControllerStatus at
    1 kHz: the recorder takes the decimated copy). The recording copy is always sent.

    ``bus``: the process's LocalBus when a placement put several nodes in it: the message
    object goes to the inputs of this process, the encoded one to Zenoh for the others.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        qos: str,
        record_key: str | None = None,
        record_every: int = 0,
        record_qos: str = "bulk",
        only_when_matched: bool = False,
        bus: LocalBus | None = None,
    ) -> None:
        if qos not in _QOS:
            raise ValueError(f"qos {qos!r}: allowed values: control, event, bulk, estop")
        if record_every < 0:
            raise ValueError(f"record.every must be >= 0, got {record_every}")
        self.key = key
        self._bus = bus
        # With a bus, Zenoh carries a message to the other processes only.
        where = {} if bus is None else {"allowed_destination": zenoh.Locality.REMOTE}
        self._pub = session.declare_publisher(key, **_QOS[qos], **where)
        self._seq = 0
        self.sent = 0
        self._calls = 0  # puts asked for: numbers the recording copies of tick-less messages
        self.skipped = 0  # puts not made: nobody matched (only_when_matched)
        self._every = record_every
        self._rec_key = record_key
        self._rec = (
            session.declare_publisher(record_key, **_QOS[record_qos], **where)
            if record_key is not None and record_every > 0
            else None
        )
        self.matched = True
        self._matching = None
        if only_when_matched:
            # The callback only stores a bool; the loop reads it (no Zenoh call per tick).
            self._matching = self._pub.declare_matching_listener(self._on_matching)
            self.matched = self._pub.matching_status.matching

    def _on_matching(self, status: Any) -> None:
        self.matched = status.matching

    def _copy_due(self, tick: int) -> bool:
        """Whether the recording copy takes this message (by tick; tick-less: by count)."""
        return self._rec is not None and (tick if tick >= 0 else self._calls + 1) % self._every == 0

    def wanted(self, tick: int) -> bool:
        """Whether ``put`` of a message of ``tick`` would send anything."""
        return (
            self.matched
            or self._copy_due(tick)
            or (self._bus is not None and bool(self._bus.subscribers(self.key)))
        )

    def put(self, msg: Message) -> None:
        """Publish ``msg`` numbered by this publisher (its ``seq``: 1, 2, ... per key; the
        one place a seq is set, a message built with another is a cheap copy)."""
        seq = self._seq = self._seq + 1
        if msg.seq != seq:
            msg = msg.replace(seq=seq)
        copy = self._copy_due(msg.tick)
        self._calls += 1
        local = 0
        if self._bus is not None:
            local = self._bus.deliver(self.key, msg)
            if copy:
                self._bus.deliver(self._rec_key, msg)  # type: ignore[arg-type]
            if self._bus.alone:
                self.sent += 1
                return
        matched = self.matched
        if not matched:
            if local:
                self.sent += 1
            else:
                self.skipped += 1
            if not copy:
                return
        payload = msg.to_bytes()
        if matched:
            self._pub.put(payload)
            self.sent += 1
        if copy:
            self._rec.put(payload)

    def wait_matched(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a subscriber's route (a fresh session learns them
        in a few ms after it opens); True if one matched."""
        end = time.monotonic() + timeout
        while not self._pub.matching_status.matching:
            if time.monotonic() >= end:
                return False
            time.sleep(0.002)
        return True

    def put_bytes(self, payload: bytes) -> None:
        self._pub.put(payload)
        self.sent += 1

    def undeclare(self) -> None:
        if self._matching is not None:
            self._matching.undeclare()
        self._pub.undeclare()
        if self._rec is not None:
            self._rec.undeclare()
