"""The two HMI wire codecs against the hex vectors of docs/protocol.md, both directions."""

from __future__ import annotations

import binascii
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import hmi_wire as w
from tests.vectors import haptic_reply, read_vector, state_sample

DOC = Path(__file__).parent.parent / "docs" / "protocol.md"
VECTOR_NAMES = (
    "tele-v1-state",
    "tele-v1-haptic",
    "tello-hmi-state",
    "tello-hmi-haptic-clean",
    "tello-hmi-haptic-legacy",
)


def _same_sample(a: w.HmiSample, b: w.HmiSample) -> None:
    assert a.time == b.time
    assert a.seq == b.seq
    for name in ("com_pos", "com_vel", "cop", "torso_rpy", "foot_pos", "foot_vel", "wrench"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.contact == b.contact


# -- the vectors in the doc are the vectors in tests/vectors --------------------------
def _doc_vectors() -> dict[str, bytes]:
    text = DOC.read_text()
    out = {}
    for m in re.finditer(r"<!-- vector: ([\w-]+) -->\s*```text\n(.*?)```", text, re.S):
        out[m.group(1)] = bytes.fromhex("".join(m.group(2).split()))
    return out


def test_doc_carries_every_vector_verbatim() -> None:
    doc = _doc_vectors()
    assert set(doc) == set(VECTOR_NAMES)
    for name in VECTOR_NAMES:
        assert doc[name] == read_vector(name), name


# -- tele-v1 --------------------------------------------------------------------------
def test_tele_state_vector_both_directions() -> None:
    data = read_vector("tele-v1-state")
    assert len(data) == w.TELE_STATE_SIZE == 132
    assert w.encode_state_tele(state_sample("tele-v1")) == data
    _same_sample(w.decode_state_tele(data), state_sample("tele-v1"))


def test_tele_state_vector_layout_read_independently() -> None:
    data = read_vector("tele-v1-state")
    assert data[:4] == b"TLM1" and data[4] == 1 and data[5] == 1
    flags, seq, t = struct.unpack_from("<HId", data, 6)
    assert flags == 0b101  # contact valid + left contact
    assert (seq, t) == (1234, 1.234)
    # wrench fz is float 23 of the float block at offset 20
    assert struct.unpack_from("<f", data, 20 + 4 * 23)[0] == 745.5
    assert struct.unpack_from("<I", data, 128)[0] == binascii.crc32(data[:128])


def test_tele_haptic_vector_both_directions() -> None:
    data = read_vector("tele-v1-haptic")
    assert len(data) == w.TELE_HAPTIC_SIZE == 40
    assert w.encode_haptic_tele(haptic_reply()) == data
    r = w.decode_haptic_tele(data)
    assert (r.seq, r.time, r.flags) == (1234, 1.234, 0)
    np.testing.assert_array_equal(r.force, [12.5, -40.0])
    np.testing.assert_array_equal(r.limits, [120.0, 80.0])
    assert struct.unpack_from("<I", data, 36)[0] == binascii.crc32(data[:36])


@pytest.mark.parametrize("name", ["tele-v1-state", "tele-v1-haptic"])
def test_tele_every_single_byte_corruption_is_refused(name: str) -> None:
    data = read_vector(name)
    decode = w.decode_state_tele if "state" in name else w.decode_haptic_tele
    for i in range(len(data)):
        bad = bytearray(data)
        bad[i] ^= 0x5A
        with pytest.raises(w.WireError) as exc:
            decode(bytes(bad))
        expected = {0: "magic", 1: "magic", 2: "magic", 3: "magic", 4: "version", 5: "kind"}
        assert exc.value.reason == expected.get(i, "checksum"), i


def test_tele_sizes_refused() -> None:
    data = read_vector("tele-v1-state")
    for bad in (b"", data[:-1], data + b"\0"):
        with pytest.raises(w.WireError) as exc:
            w.decode_state_tele(bad)
        assert exc.value.reason == "size"


# -- tello-hmi ------------------------------------------------------------------------
def test_tello_state_vector_both_directions() -> None:
    data = read_vector("tello-hmi-state")
    assert len(data) == w.TELLO_STATE_SIZE == 161
    assert w.encode_state_tello(state_sample("tello-hmi")) == data
    s = w.decode_state_tello(data)
    _same_sample(s, state_sample("tello-hmi"))
    np.testing.assert_array_equal(s.rotation, np.eye(3))
    np.testing.assert_array_equal(s.arms, state_sample("tello-hmi").arms)
    assert data[160] == sum(data[:160]) % 256


def test_tello_state_field_order_read_independently() -> None:
    data = read_vector("tello-hmi-state")
    v = struct.unpack_from("<40f", data)
    named = dict(zip(w.TELLO_STATE_NAMES, v, strict=True))
    assert named["t"] == 1.25
    assert (named["xH"], named["dxH"], named["pxH"]) == (0.125, 0.5, 0.09375)
    assert (named["yH"], named["dyH"], named["pyH"]) == (-0.0625, 0.25, -0.03125)
    # right foot first on this wire; our rows are LEFT=0, RIGHT=1
    assert (named["fxH_R"], named["fyH_R"], named["fzH_R"]) == (-0.03125, -0.09375, 0.0625)
    assert (named["fxH_L"], named["fyH_L"], named["fzH_L"]) == (0.03125, 0.09375, 0.0)
    assert named["fdzH_R"] == 0.5
    assert named["r_elbow"] == 0.5 and named["l_elbow"] == 0.0


def test_tello_rotation_is_column_major() -> None:
    s = state_sample("tello-hmi")
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # yaw +90 deg
    s.rotation = rot
    data = w.encode_state_tello(s)
    v = struct.unpack_from("<40f", data)
    named = dict(zip(w.TELLO_STATE_NAMES, v, strict=True))
    assert (named["r21"], named["r12"]) == (1.0, -1.0)
    np.testing.assert_array_equal(w.decode_state_tello(data).rotation, rot)


def test_tello_haptic_clean_vector_both_directions() -> None:
    data = read_vector("tello-hmi-haptic-clean")
    assert len(data) == 49
    assert w.encode_haptic_tello(haptic_reply(), "clean") == data
    assert data[48] == sum(data[:48]) % 256
    r = w.decode_haptic_tello(data, "clean")
    np.testing.assert_array_equal(r.force, [12.5, -40.0])
    np.testing.assert_array_equal(r.limits, [120.0, 80.0])
    assert r.gain == 1.0 and r.tare_arms == 0.0


def test_tello_haptic_legacy_vector_both_directions() -> None:
    data = read_vector("tello-hmi-haptic-legacy")
    assert len(data) == 48
    assert w.encode_haptic_tello(haptic_reply(), "legacy") == data
    clean = read_vector("tello-hmi-haptic-clean")
    assert data[:44] == clean[:44]
    assert data[44] == (clean[44] + sum(clean[:44])) % 256  # the quirk: sum added into byte 44
    r = w.decode_haptic_tello(data, "legacy")
    np.testing.assert_array_equal(r.force, [12.5, -40.0])
    assert r.tare_arms == 0.0


def test_tello_legacy_undoes_the_quirk_for_any_tare_arms() -> None:
    reply = haptic_reply()
    reply.tare_arms = 1.0  # byte 44 of 1.0f is 0x00, its last byte 0x3f
    reply.gain = -3.5
    back = w.decode_haptic_tello(w.encode_haptic_tello(reply, "legacy"), "legacy")
    assert (back.tare_arms, back.gain) == (1.0, -3.5)


def test_tello_single_byte_corruption_is_refused() -> None:
    for name, decode in (
        ("tello-hmi-state", w.decode_state_tello),
        ("tello-hmi-haptic-clean", lambda d: w.decode_haptic_tello(d, "clean")),
    ):
        data = read_vector(name)
        for i in range(len(data)):
            bad = bytearray(data)
            bad[i] = (bad[i] + 1 + i % 200) % 256
            with pytest.raises(w.WireError) as exc:
                decode(bytes(bad))
            assert exc.value.reason == "checksum"


# -- round trips of arbitrary float32 content -----------------------------------------
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    vals=st.lists(f32, min_size=27, max_size=27),
    seq=st.integers(0, 2**32 - 1),
    t=st.floats(0, 1e6),
    contact=st.sampled_from([None, (True, True), (False, True), (True, False)]),
)
def test_tele_state_round_trip(vals, seq, t, contact) -> None:
    v = np.array(vals)
    s = w.HmiSample(
        time=t, seq=seq, com_pos=v[0:2], com_vel=v[2:4], cop=v[4:6], torso_rpy=v[6:9],
        foot_pos=v[9:15].reshape(2, 3), foot_vel=v[15:21].reshape(2, 3), wrench=v[21:27],
        contact=contact,
    )  # fmt: skip
    _same_sample(w.decode_state_tele(w.encode_state_tele(s)), s)


@settings(max_examples=200, deadline=None)
@given(vals=st.lists(f32, min_size=40, max_size=40))
def test_tello_state_round_trip(vals) -> None:
    v = np.array(vals, dtype=np.float32)
    data = struct.pack("<40f", *v) + bytes([sum(struct.pack("<40f", *v)) % 256])
    s = w.decode_state_tello(data)
    assert w.encode_state_tello(s) == data


@pytest.mark.parametrize("codec", ["tele-v1", "tello-hmi"])
@pytest.mark.parametrize("checksum", ["clean", "legacy"])
def test_codec_object_sizes_and_round_trip(codec: str, checksum: str) -> None:
    c = w.Codec(codec, checksum)
    s = state_sample(codec)
    assert len(c.encode_state(s)) == c.state_size
    _same_sample(c.decode_state(c.encode_state(s)), s)
    r = haptic_reply()
    data = c.encode_haptic(r)
    assert len(data) == c.haptic_size
    np.testing.assert_array_equal(c.decode_haptic(data).force, r.force)


def test_codec_refuses_unknown_names() -> None:
    with pytest.raises(ValueError, match="allowed"):
        w.Codec("tele-v2")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="allowed"):
        w.Codec("tello-hmi", "fancy")  # type: ignore[arg-type]


def test_sum8_is_the_byte_sum_mod_256_at_every_length() -> None:
    rng = np.random.default_rng(0)
    for n in range(0, 600):
        for data in (rng.integers(0, 256, n, np.uint8).tobytes(), b"\xff" * n):
            assert w.sum8(data) == sum(data) % 256, n
            assert w.sum8(memoryview(data)) == sum(data) % 256, n
