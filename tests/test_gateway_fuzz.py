"""Fuzz: random and mutated datagrams over a real UDP socket into the gateway node.

The gateway must never crash, publish nothing for a rejected packet, count every
rejection under the right reason, and ignore (no reply, no HumanState) other sources.
The oracle below knows why each datagram it builds is bad, independently of the gateway.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import struct
import time
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import hmi_wire as w
from common.config import load
from common.messages import HumanState
from common.runtime.client import Subscription
from common.runtime.session import open_session
from services.hmi_gateway.config import CodecConfig, HmiGatewayConfig, LinkConfig, UdpConfig
from services.hmi_gateway.core import GatewayCore
from services.hmi_gateway.node import HmiGatewayNode
from services.hmi_gateway.validate import REJECT_REASONS
from tests.vectors import state_sample

pytestmark = pytest.mark.alone

OTHER_HOST = "127.0.0.2"  # also loopback on Linux, but not in the allowlist


class Oracle:
    """Builds datagrams and the reason each should be rejected for (None = accepted)."""

    def __init__(self, codec: str, rng: np.random.Generator) -> None:
        self.codec = codec
        self.rng = rng
        self.last = 0  # last accepted seq / tick
        self.last_bytes: bytes | None = None
        self.accepted: list[int] = []

    def _sample(self, key: int) -> w.HmiSample:
        s = state_sample(self.codec)
        r = self.rng
        s.com_pos = s.com_pos + r.uniform(-0.1, 0.1, 2)
        s.foot_pos = s.foot_pos + np.c_[r.uniform(-0.05, 0.05, (2, 2)), np.zeros(2)]
        s.wrench = s.wrench + (r.uniform(-10, 10, 6) if self.codec == "tele-v1" else 0.0)
        if self.codec == "tele-v1":
            s.seq = key % 2**32
            s.time = key * 0.001
        else:
            s.time = key * 0.001  # tick = round(t / dt) = key
        return s

    def _encode(self, s: w.HmiSample) -> bytes:
        return w.encode_state_tele(s) if self.codec == "tele-v1" else w.encode_state_tello(s)

    def _reseal(self, buf: bytearray) -> bytes:
        """Fix the checksum after a mutation, so that the mutation is what gets caught."""
        if self.codec == "tele-v1":
            buf[-4:] = struct.pack("<I", zlib.crc32(bytes(buf[:-4])))
        else:
            buf[-1] = sum(buf[:-1]) % 256
        return bytes(buf)

    def _float_offset(self, i: int) -> int:
        return (20 + 4 * i) if self.codec == "tele-v1" else 4 * i

    def next(self) -> tuple[bytes, str | None, bool]:
        """(datagram, expected reason, from the other source)."""
        r = self.rng
        kinds = ["valid"] * 6 + [
            "size", "checksum", "nonfinite", "range", "duplicate", "reordered", "source",
            "random",
        ]  # fmt: skip
        if self.codec == "tele-v1":
            kinds += ["magic", "version", "kind"]
        kind = kinds[r.integers(len(kinds))]
        new_key = self.last + 1 + (int(r.integers(1, 6)) if r.random() < 0.05 else 0)
        good = self._encode(self._sample(new_key))
        nfloat = w.TELE_STATE_NFLOAT if self.codec == "tele-v1" else w.TELLO_STATE_NFLOAT
        if kind == "valid" or (kind in ("duplicate", "reordered") and self.last_bytes is None):
            self.last = new_key
            self.last_bytes = good
            self.accepted.append(new_key)
            return good, None, False
        if kind == "source":
            return good, "source", True
        if kind == "size":
            n = len(good)
            cut = int(r.integers(0, 2 * n + 1))
            if cut == n:
                cut = n + 1
            data = good[:cut] if cut < n else good + bytes(r.integers(0, 256, cut - n, np.uint8))
            return data, "size", False
        if kind == "checksum":
            buf = bytearray(good)
            lo = 6 if self.codec == "tele-v1" else 0  # past magic/version/kind
            i = int(r.integers(lo, len(buf)))
            buf[i] ^= int(r.integers(1, 256))
            return bytes(buf), "checksum", False
        if kind in ("magic", "version", "kind"):
            buf = bytearray(good)
            if kind == "magic":
                buf[int(r.integers(0, 4))] ^= int(r.integers(1, 256))
            else:
                i = 4 if kind == "version" else 5
                buf[i] = (buf[i] + int(r.integers(1, 256))) % 256
            return self._reseal(buf), kind, False
        if kind == "nonfinite":
            buf = bytearray(good)
            i = int(r.integers(0, nfloat))
            value = [math.nan, math.inf, -math.inf][int(r.integers(3))]
            struct.pack_into("<f", buf, self._float_offset(i), value)
            return self._reseal(buf), "nonfinite", False
        if kind == "range":
            buf = bytearray(good)
            if self.codec == "tele-v1":
                i = int(r.integers(0, nfloat))
            else:  # skip t (0: a range error there changes the tick instead)
                i = int(r.choice([1, 2, 3, 4, 5, 6, *range(7, 16), *range(19, 39)]))
            struct.pack_into("<f", buf, self._float_offset(i), float(r.choice([-1, 1]) * 1e4))
            return self._reseal(buf), "range", False
        if kind == "duplicate":
            return self.last_bytes, "duplicate", False
        if kind == "reordered":
            old = self.last - int(r.integers(1, 1000))
            if old < 0:  # before the first packet: its time would be out of range
                return self.last_bytes, "duplicate", False
            return self._encode(self._sample(old)), "reordered", False
        # random bytes, never of a valid packet
        n = int(r.integers(0, 300))
        data = bytearray(r.integers(0, 256, n, np.uint8).tobytes())
        size = w.TELE_STATE_SIZE if self.codec == "tele-v1" else w.TELLO_STATE_SIZE
        if n != size:
            return bytes(data), "size", False
        if self.codec == "tele-v1":
            data[0] = ord("X")
            return bytes(data), "magic", False
        data[-1] = (sum(data[:-1]) + 1) % 256
        return bytes(data), "checksum", False


def _fuzz(make_cfg, codec: str, n: int, seed: int) -> None:
    cfg = make_cfg(
        HmiGatewayConfig,
        udp=UdpConfig(bind_host="127.0.0.1", bind_port=0),
        codec=CodecConfig(name=codec),
        link=LinkConfig(timeout_s=3600.0),  # no resync: every "reordered" must be refused
    )
    cfg = dataclasses.replace(cfg, timing=dataclasses.replace(cfg.timing, mode="realtime"))
    session = open_session(cfg.zenoh)
    node = HmiGatewayNode(cfg, session=session)
    humans = Subscription(session, node.keys.human_state, HumanState, capacity=16384)
    node.start()
    me = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    me.bind(("127.0.0.1", 0))
    me.setblocking(False)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind((OTHER_HOST, 0))
    other.setblocking(False)
    oracle = Oracle(codec, np.random.default_rng(seed))
    expected = dict.fromkeys(REJECT_REASONS, 0)
    published: list[int] = []
    replies = 0
    sent = 0

    def handled() -> int:
        c = node.core.counters
        return c["packets_accepted"] + c["packets_rejected"]

    try:
        while sent < n:
            for _ in range(min(50, n - sent)):
                data, reason, foreign = oracle.next()
                (other if foreign else me).sendto(data, node.address)
                sent += 1
                if reason is not None:
                    expected[reason] += 1
            deadline = time.monotonic() + 10.0
            while handled() < sent and time.monotonic() < deadline:
                time.sleep(0.0002)
            assert handled() == sent, "the gateway stopped handling datagrams"
            while True:
                try:
                    me.recvfrom(2048)
                    replies += 1
                except BlockingIOError:
                    break
            published += [h.tick for h in humans.drain()]
        time.sleep(0.2)
        published += [h.tick for h in humans.drain()]
        assert node._loop_thread.is_alive(), "the gateway loop died"
        counters = node.core.counters
        for reason in REJECT_REASONS:
            assert counters[f"rejected_{reason}"] == expected[reason], reason
        assert counters["packets_accepted"] == len(oracle.accepted)
        assert counters["packets_rejected"] == sum(expected.values())
        # exactly one HumanState per accepted packet, none for a rejected one
        assert published == oracle.accepted
        # the other source never got an answer
        with pytest.raises(BlockingIOError):
            other.recvfrom(2048)
        # every accepted packet and every retransmitted duplicate was answered
        time.sleep(0.05)
        while True:
            try:
                me.recvfrom(2048)
                replies += 1
            except BlockingIOError:
                break
        assert replies == len(oracle.accepted) + node.counters.get("retransmits", 0)
        assert expected["duplicate"] > 0 and expected["source"] > 0
    finally:
        node.stop()
        node.join()
        me.close()
        other.close()
        humans.undeclare()
        session.close()


@pytest.mark.slow
def test_fuzz_100k_datagrams_tele_v1(make_cfg) -> None:
    _fuzz(make_cfg, "tele-v1", 100_000, seed=1)


@pytest.mark.slow
def test_fuzz_20k_datagrams_tello_hmi(make_cfg) -> None:
    _fuzz(make_cfg, "tello-hmi", 20_000, seed=2)


def test_fuzz_short_both_codecs(make_cfg) -> None:
    _fuzz(make_cfg, "tele-v1", 3000, seed=3)
    _fuzz(make_cfg, "tello-hmi", 3000, seed=4)


# -- arbitrary bytes into the pure core (hypothesis) -------------------------------------
_CORES = {c: GatewayCore(load(HmiGatewayConfig, overrides=[f'codec.name="{c}"'], env={}))
          for c in ("tele-v1", "tello-hmi")}  # fmt: skip


@settings(max_examples=3000, deadline=None)
@given(data=st.binary(max_size=400), codec=st.sampled_from(["tele-v1", "tello-hmi"]))
def test_any_bytes_get_exactly_one_verdict(data: bytes, codec: str) -> None:
    core = _CORES[codec]
    before = dict(core.counters)
    v = core.on_datagram(data, ("127.0.0.1", 1), 0.0)
    assert (v.human is None) != (v.reason is None)
    changed = {k for k in core.counters if core.counters[k] != before.get(k, 0)}
    if v.reason is not None:
        assert v.reason in REJECT_REASONS
        assert changed == {"packets_rejected", f"rejected_{v.reason}"}
    else:
        assert "packets_accepted" in changed
        assert np.isfinite(v.human.com_pos).all()
