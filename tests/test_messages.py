"""Message codec: round trips, and only DecodeError for any bad payload."""

from __future__ import annotations

import contextlib
import dataclasses

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    DecodeError,
    Event,
    Message,
    RobotState,
    decode_any,
    to_jsonable,
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
scalars = {
    "int": st.integers(-(2**62), 2**62),
    "float": finite,
    "bool": st.booleans(),
    "str": st.text(max_size=20),
    "dict": st.dictionaries(
        st.text(max_size=8),
        st.one_of(st.integers(-100, 100), finite, st.text(max_size=8)),
        max_size=4,
    ),
}


@st.composite
def messages(draw, cls: type[Message]) -> Message:
    kwargs = {}
    for f in dataclasses.fields(cls):
        shape = f.metadata.get("shape")
        if shape is not None:
            n = int(np.prod(shape))
            if f.metadata["dtype"].kind == "b":
                vals = draw(st.lists(st.booleans(), min_size=n, max_size=n))
                kwargs[f.name] = np.array(vals, dtype=bool).reshape(shape)
            else:
                vals = draw(st.lists(finite, min_size=n, max_size=n))
                kwargs[f.name] = np.array(vals).reshape(shape)
        else:
            type_name = str(f.type).split("[")[0]
            kwargs[f.name] = draw(scalars[type_name])
    return cls(**kwargs)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.KIND)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_round_trip(cls: type[Message], data) -> None:
    msg = data.draw(messages(cls))
    payload = msg.to_bytes()
    back = cls.from_bytes(payload)
    assert back == msg
    assert decode_any(payload) == msg
    assert to_jsonable(back)["k"] == cls.KIND


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.KIND)
@settings(max_examples=150, deadline=None)
@given(junk=st.binary(max_size=400))
def test_random_bytes_raise_only_decode_error(cls: type[Message], junk: bytes) -> None:
    with contextlib.suppress(DecodeError):
        cls.from_bytes(junk)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.KIND)
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_truncated_or_mutated_raise_only_decode_error(cls: type[Message], data) -> None:
    payload = bytearray(data.draw(messages(cls)).to_bytes())
    cut = data.draw(st.integers(0, len(payload) - 1))
    with pytest.raises(DecodeError):
        cls.from_bytes(bytes(payload[:cut]))
    i = data.draw(st.integers(0, len(payload) - 1))
    payload[i] = data.draw(st.integers(0, 255))
    with contextlib.suppress(DecodeError):
        cls.from_bytes(bytes(payload))


def _raw(msg: Message) -> dict:
    return msgpack.unpackb(msg.to_bytes(), raw=False)


def test_rejects_each_defect_with_a_reason() -> None:
    good = _raw(RobotState())
    cases = {
        "schema version": {**good, "v": SCHEMA_VERSION + 1},
        "message kind": {**good, "k": "HumanState"},
        "missing field 'qpos'": {k: v for k, v in good.items() if k != "qpos"},
        "bytes, expected": {**good, "qvel": good["qvel"][:-8]},
        "non-finite": {**good, "com_pos": np.array([0.0, np.nan, 0.0]).tobytes()},
        "expected int": {**good, "tick": 1.5},
        "expected bool": {**good, "fallen": 1},
        "expected array bytes": {**good, "qpos": [0.0] * 17},
    }
    for reason, raw in cases.items():
        with pytest.raises(DecodeError, match=reason):
            RobotState.from_bytes(msgpack.packb(raw, use_bin_type=True))
    with pytest.raises(DecodeError, match="non-finite"):
        Event.from_bytes(msgpack.packb({**_raw(Event()), "t": float("inf")}))
    with pytest.raises(DecodeError, match="payload"):
        Event.from_bytes(msgpack.packb({**_raw(Event()), "payload": {"x": float("nan")}}))


def test_constructor_checks_shape_and_freezes_arrays() -> None:
    with pytest.raises(ValueError, match="shape"):
        RobotState(qpos=np.zeros(16))
    q = np.zeros(17)
    msg = RobotState(qpos=q)
    q[0] = 1.0  # the message keeps its own copy
    assert msg.qpos[0] == 0.0
    with pytest.raises(ValueError):
        msg.qpos[0] = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        msg.tick = 3  # type: ignore[misc]
