"""Inbound validation: each rejection reason, sequence rules, the HumanState it makes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common import hmi_wire as w
from common.config import load
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.validate import InboundValidator, seq_delta
from tests.vectors import read_vector, state_sample

SRC = ("127.0.0.1", 40000)


def _val(codec: str = "tele-v1", *sets: str) -> InboundValidator:
    return InboundValidator(
        load(HmiGatewayConfig, overrides=[f'codec.name="{codec}"', *sets], env={})
    )


def _pkt(seq: int, **changes) -> bytes:
    s = state_sample("tele-v1")
    s.seq = seq
    for k, v in changes.items():
        setattr(s, k, v)
    return w.encode_state_tele(s)


def test_vector_becomes_one_human_state() -> None:
    v = _val().check(read_vector("tele-v1-state"), SRC, now=5.0)
    h = v.human
    assert h is not None and v.reason is None
    assert (h.tick, h.source_seq, h.crio_time, h.t) == (1234, 1234, 1.234, 5.0)
    np.testing.assert_array_equal(h.com_pos, [0.125, -0.0625])
    np.testing.assert_array_equal(h.foot_pos[1], [-0.03125, -0.09375, 0.0625])
    np.testing.assert_array_equal(h.wrench, [1.5, -2.0, 745.5, 0.25, -0.5, 0.0])
    assert list(h.contact) == [True, False]


def test_tello_vector_rows_left_right_and_tick_from_time() -> None:
    v = _val("tello-hmi").check(read_vector("tello-hmi-state"), SRC, now=0.0)
    h = v.human
    assert h is not None
    assert h.tick == 1250 and h.source_seq == 1250  # round(1.25 s / 1 ms)
    np.testing.assert_array_equal(h.foot_pos[0], [0.03125, 0.09375, 0.0])  # LEFT
    np.testing.assert_array_equal(h.foot_pos[1], [-0.03125, -0.09375, 0.0625])  # RIGHT
    assert list(h.contact) == [True, False]  # 62.5 mm > 7 mm: right foot in swing


def test_source_allowlist_hosts_and_host_port() -> None:
    data = read_vector("tele-v1-state")
    assert _val().check(data, ("10.0.0.5", 54003), 0.0).reason == "source"
    v = _val("tele-v1", 'udp.allow=["10.0.0.5:6000"]')
    assert v.check(data, ("10.0.0.5", 6001), 0.0).reason == "source"
    assert v.check(data, ("127.0.0.1", 6000), 0.0).reason == "source"
    assert v.check(data, ("10.0.0.5", 6000), 0.0).human is not None


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"com_pos": np.array([math.nan, 0.0])}, "nonfinite"),
        ({"wrench": np.array([0, 0, math.inf, 0, 0, 0.0])}, "nonfinite"),
        ({"time": math.nan}, "nonfinite"),
        ({"com_pos": np.array([0.61, 0.0])}, "range"),
        ({"com_vel": np.array([0.0, -3.5])}, "range"),
        ({"foot_pos": np.array([[0, 0, -0.06], [0, 0, 0.0]])}, "range"),
        ({"time": -1.0}, "range"),
        ({"wrench": np.array([0, 0, 6000.0, 0, 0, 0])}, "range"),
    ],
)
def test_values_refused(changes: dict, reason: str) -> None:
    assert _val().check(_pkt(1, **changes), SRC, 0.0).reason == reason


def test_tello_rotation_arms_and_trigger_ranges() -> None:
    for field, value in (("rotation", np.eye(3) * 1.1), ("arms", np.full(8, 4.0))):
        s = state_sample("tello-hmi")
        setattr(s, field, value)
        assert _val("tello-hmi").check(w.encode_state_tello(s), SRC, 0.0).reason == "range"
    s = state_sample("tello-hmi")
    s.dsp_trigger = math.inf
    assert _val("tello-hmi").check(w.encode_state_tello(s), SRC, 0.0).reason == "nonfinite"


def test_structural_reasons_come_from_the_codec() -> None:
    val = _val()
    good = _pkt(1)
    assert val.check(good[:-1], SRC, 0.0).reason == "size"
    assert val.check(b"XXXX" + good[4:], SRC, 0.0).reason == "magic"
    bad = bytearray(good)
    bad[60] ^= 1
    assert val.check(bytes(bad), SRC, 0.0).reason == "checksum"
    # the tello-hmi decoder refuses a tele-v1 packet by size
    assert _val("tello-hmi").check(good, SRC, 0.0).reason == "size"


def test_duplicate_reordered_gap_and_wrap() -> None:
    val = _val()
    assert val.check(_pkt(10), SRC, 0.0).human is not None
    assert val.check(_pkt(10), SRC, 0.0).reason == "duplicate"
    assert val.check(_pkt(9), SRC, 0.0).reason == "reordered"
    v = val.check(_pkt(13), SRC, 0.0)
    assert v.human is not None and v.gap == 2
    val = _val()
    assert val.check(_pkt(2**32 - 1), SRC, 0.0).human is not None
    v = val.check(_pkt(0), SRC, 0.0)  # wraps: newer
    assert v.human is not None and v.gap == 0
    assert val.check(_pkt(2**32 - 2), SRC, 0.0).reason == "reordered"
    assert seq_delta(5, 2**32 - 3) == 8 and seq_delta(2**32 - 3, 5) == -8


def test_an_older_seq_is_accepted_only_as_a_resync_after_link_loss() -> None:
    val = _val()
    val.check(_pkt(500), SRC, 0.0)
    assert val.check(_pkt(3), SRC, 0.0).reason == "reordered"
    v = val.check(_pkt(3), SRC, 0.0, allow_resync=True)
    assert v.human is not None and v.resync
    assert val.check(_pkt(4), SRC, 0.0).human is not None


def test_tello_duplicate_and_reordered_by_tick() -> None:
    val = _val("tello-hmi")
    s = state_sample("tello-hmi")
    assert val.check(w.encode_state_tello(s), SRC, 0.0).human is not None
    s.time = 1.2502  # rounds to the same tick
    assert val.check(w.encode_state_tello(s), SRC, 0.0).reason == "duplicate"
    s.time = 1.0
    assert val.check(w.encode_state_tello(s), SRC, 0.0).reason == "reordered"


def test_contact_hysteresis_from_foot_z() -> None:
    val = _val("tello-hmi")
    s = state_sample("tello-hmi")
    contacts = []
    for i, z in enumerate([0.0, 0.005, 0.008, 0.006, 0.005, 0.003, 0.006]):
        s.time = 2.0 + i * 0.001
        s.foot_pos = np.array([[0.0, 0.09, z], [0.0, -0.09, 0.0]])
        contacts.append(bool(val.check(w.encode_state_tello(s), SRC, 0.0).human.contact[0]))
    # swing only above 7 mm, contact again only below 4 mm
    assert contacts == [True, True, False, False, False, True, True]


def _one_by_one(val: InboundValidator) -> InboundValidator:
    """The same validator with its one-comparison fast path off: every check in turn."""
    val._fast_limits = np.full(val._fast_limits.size, -1.0)
    return val


def _edge_values(rng: np.random.Generator, limit: float, dtype: type) -> float:
    lim = float(dtype(limit))
    return float(
        rng.choice(
            [
                lim,
                -lim,
                float(np.nextafter(dtype(lim), dtype(np.inf))),
                float(-np.nextafter(dtype(lim), dtype(np.inf))),
                float(np.nextafter(dtype(lim), dtype(0))),
                math.nan,
                math.inf,
                -math.inf,
                0.0,
                float(rng.uniform(-2.0, 2.0) * lim),
            ]
        )
    )


def _tele_sample(values: np.ndarray, time: float) -> w.HmiSample:
    return w.HmiSample.from_values(time, 1, values)


@pytest.mark.parametrize(
    "sets, seen",
    [
        ((), {None, "nonfinite", "range"}),
        (("ranges.cop=[0.8, 0.0]",), {None, "nonfinite", "range"}),
        (("ranges.cop=[0.8, -0.1]",), {"nonfinite", "range"}),  # no fast path: all refused
    ],
)
def test_the_fast_path_gives_the_reason_of_the_checks_one_by_one_tele(sets, seen) -> None:
    fast, slow = _val("tele-v1", *sets), _one_by_one(_val("tele-v1", *sets))
    rng = np.random.default_rng(7)
    limits = np.abs(slow._limits)
    reasons = set()
    for _ in range(4000):
        values = rng.uniform(-0.5, 0.5, 27) * limits
        values[[11, 14]] = rng.uniform(0.0, 0.3, 2)  # foot z
        for i in rng.choice(27, size=int(rng.integers(0, 3)), replace=False):
            values[i] = _edge_values(rng, limits[i], np.float64)
        if rng.random() < 0.2:
            values[int(rng.choice([11, 14]))] = rng.choice([-0.05, -0.0500001, -0.2])
        if rng.random() < 0.5:  # the cop's own range (zero or negative in some cases)
            values[5] = rng.choice([0.0, 0.05, -0.05])
        time = float(rng.choice([1.0, 0.0, -1e-9, 1.0e7, 1.0e7 + 1.0, math.nan, math.inf]))
        s = _tele_sample(values, time)
        reason = slow._check_values(s)
        assert fast._check_values(s) == reason, (values, time)
        reasons.add(reason)
    assert reasons == seen


def test_the_fast_path_gives_the_reason_of_the_checks_one_by_one_tello() -> None:
    fast, slow = _val("tello-hmi"), _one_by_one(_val("tello-hmi"))
    rng = np.random.default_rng(8)
    good = w.encode_state_tello(state_sample("tello-hmi"))
    limits = fast._packet_limits(load(HmiGatewayConfig, env={}))  # tello-hmi order
    reasons = set()
    for _ in range(3000):
        floats = np.frombuffer(good, dtype="<f4", count=40).copy()
        for i in rng.choice(40, size=int(rng.integers(0, 3)), replace=False):
            floats[i] = np.float32(_edge_values(rng, limits[i], np.float32))
        body = floats.astype("<f4").tobytes()
        s = w.decode_state_tello(body + bytes([w.sum8(body)]))
        reason = slow._check_values(s)
        assert fast._check_values(s) == reason, floats
        reasons.add(reason)
    assert {None, "nonfinite", "range"} <= reasons
