"""Message codec: round trips, and only DecodeError for any bad payload."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import inspect
import pickle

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
    Health,
    HumanState,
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


def _wire(msg: Message) -> list:
    return msgpack.unpackb(msg.to_bytes(), raw=False)


def _slot(cls: type[Message], name: str) -> int:
    return cls._LAYOUT.slots.index(name)


def _with(wire: list, cls: type[Message], name: str, value: object) -> bytes:
    wire = list(wire)
    wire[_slot(cls, name)] = value
    return msgpack.packb(wire, use_bin_type=True)


def _float_fields(cls: type[Message]) -> list[dataclasses.Field]:
    return [
        f
        for f in dataclasses.fields(cls)
        if "shape" in f.metadata and f.metadata["dtype"].kind == "f"
    ]


def test_wire_layout_is_one_array_with_one_float64_block() -> None:
    rng = np.random.default_rng(1)
    msg = RobotState(
        seq=5, tick=9, t=0.009, qpos=rng.normal(size=17), foot_quat=rng.normal(size=(2, 4))
    )
    wire = _wire(msg)
    assert wire[:5] == [SCHEMA_VERSION, "RobotState", 5, 9, 0.009]
    assert wire[5] is False  # fallen, the only other scalar
    block = b"".join(
        np.ascontiguousarray(getattr(msg, f.name), dtype="<f8").tobytes()
        for f in _float_fields(RobotState)
    )
    assert wire[6] == block and len(wire) == 7
    human = _wire(HumanState(contact=np.array([False, True])))
    assert human[_slot(HumanState, "contact")] == 0b10  # bit i = element i


def test_rejects_each_defect_with_a_reason() -> None:
    good = _wire(RobotState())
    packb = functools.partial(msgpack.packb, use_bin_type=True)
    arrays = good[-1]
    com_at = 8 * (17 + 16 + 10 + 12 + 1)  # com_pos[1]
    nan_block = arrays[:com_at] + np.array([np.nan]).tobytes() + arrays[com_at + 8 :]
    cases = {
        "schema version 3": _with(good, RobotState, "v", SCHEMA_VERSION + 1),
        "schema version 1": packb({"v": 1, "k": "RobotState"}),  # the old map layout
        "message kind": _with(good, RobotState, "k", "HumanState"),
        "missing field 'fallen'": packb(good[:5]),
        "8 slots, expected 7": packb([*good, 0]),
        "bytes, expected": _with(good, RobotState, "arrays", arrays[:-8]),
        "com_pos: non-finite": _with(good, RobotState, "arrays", nan_block),
        "expected int": _with(good, RobotState, "tick", 1.5),
        "expected bool": _with(good, RobotState, "fallen", 1),
        "expected array bytes": _with(good, RobotState, "arrays", [0.0] * 75),
        "not a message array": packb(7),
    }
    for reason, payload in cases.items():
        with pytest.raises(DecodeError, match=reason):
            RobotState.from_bytes(payload)
    event = _wire(Event())
    with pytest.raises(DecodeError, match="t: non-finite"):
        Event.from_bytes(_with(event, Event, "t", float("inf")))
    with pytest.raises(DecodeError, match="payload"):
        Event.from_bytes(_with(event, Event, "payload", {"x": float("nan")}))
    with pytest.raises(DecodeError, match="payload"):
        Event.from_bytes(_with(event, Event, "payload", {"x": [1.0, {"y": float("-inf")}]}))
    deep: list = [0.0]
    for _ in range(100):
        deep = [deep]
    with pytest.raises(DecodeError, match="nested too deep"):
        Event.from_bytes(_with(event, Event, "payload", {"x": deep}))
    human = _wire(HumanState())
    with pytest.raises(DecodeError, match="contact: mask 4 out of range"):
        HumanState.from_bytes(_with(human, HumanState, "contact", 4))
    with pytest.raises(DecodeError, match="contact: expected int mask"):
        HumanState.from_bytes(_with(human, HumanState, "contact", True))
    with pytest.raises(DecodeError, match="schema version 1"):
        decode_any(packb({"v": 1, "k": "RobotState"}))


@pytest.mark.parametrize(
    "cls", [c for c in MESSAGE_TYPES if _float_fields(c)], ids=lambda c: c.KIND
)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=str)
def test_every_non_finite_array_element_is_rejected(cls: type[Message], bad: float) -> None:
    """The decoder checks the whole block at once (a dot product with zeros): everywhere."""
    wire = _wire(cls())
    offset = 0
    for f in _float_fields(cls):
        for _ in range(int(np.prod(f.metadata["shape"]))):
            block = bytearray(wire[-1])
            block[offset : offset + 8] = np.array([bad]).tobytes()
            with pytest.raises(DecodeError, match=f"{cls.KIND}.{f.name}: non-finite"):
                cls.from_bytes(_with(wire, cls, "arrays", bytes(block)))
            offset += 8
    assert offset == len(wire[-1])


def test_int_in_a_float_field_decodes_as_float() -> None:
    msg = Health(t=3, loop_rate_hz=1000)
    back = Health.from_bytes(msg.to_bytes())
    assert back == msg and type(back.t) is float and type(back.loop_rate_hz) is float


def test_decoded_arrays_are_read_only_views_of_one_block() -> None:
    msg = RobotState.from_bytes(RobotState(qpos=np.arange(17.0)).to_bytes())
    for f in dataclasses.fields(RobotState):
        value = getattr(msg, f.name)
        if isinstance(value, np.ndarray):
            assert not value.flags.writeable, f.name
            assert value.shape == f.metadata["shape"]
    assert np.shares_memory(msg.qpos, msg.foot_quat.base)
    with pytest.raises(ValueError):
        msg.contact_force[0, 0] = 1.0


def test_constructor_checks_shape_and_freezes_arrays() -> None:
    with pytest.raises(ValueError, match="shape"):
        RobotState(qpos=np.zeros(16))
    with pytest.raises(ValueError, match="contact_force: shape"):
        RobotState(contact_force=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="contact: shape"):
        HumanState(contact=[True, False, True])
    q = np.zeros(17)
    msg = RobotState(qpos=q)
    q[0] = 1.0  # the message keeps its own copy
    assert msg.qpos[0] == 0.0
    with pytest.raises(ValueError):
        msg.qpos[0] = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        msg.tick = 3  # type: ignore[misc]


def test_constructor_converts_array_likes() -> None:
    msg = HumanState(com_pos=[1, 2], foot_pos=np.ones((2, 3), dtype=np.float32), contact=(1, 0))
    assert msg.com_pos.dtype == np.float64 and msg.com_pos.tolist() == [1.0, 2.0]
    assert msg.foot_pos.dtype == np.float64 and msg.foot_pos.shape == (2, 3)
    assert msg.contact.dtype == bool and msg.contact.tolist() == [True, False]
    assert not msg.contact.flags.writeable
    assert RobotState(1, 2, 0.5).tick == 2  # positional arguments, like the dataclass
    assert list(inspect.signature(RobotState).parameters) == [
        f.name for f in dataclasses.fields(RobotState)
    ]
    assert Event().payload is not Event().payload  # a fresh dict each time


def test_replace() -> None:
    msg = RobotState(tick=4, qpos=np.arange(17.0), fallen=True)
    same = msg.replace(seq=9, t=0.5)
    assert (same.seq, same.tick, same.t, same.fallen) == (9, 4, 0.5, True)
    assert same.qpos is msg.qpos  # scalars only: the immutable arrays are shared
    assert RobotState.from_bytes(same.to_bytes()) == same
    moved = msg.replace(qpos=np.ones(17))
    assert moved.qpos.tolist() == [1.0] * 17 and moved.qvel.tolist() == msg.qvel.tolist()
    assert not moved.qpos.flags.writeable
    assert RobotState.from_bytes(moved.to_bytes()) == moved
    with pytest.raises(ValueError, match="shape"):
        msg.replace(qpos=np.ones(3))
    with pytest.raises(TypeError):
        msg.replace(nope=1)
    human = HumanState(contact=[True, True])
    assert human.replace(contact=[False, True]).contact.tolist() == [False, True]
    assert msg != same and msg.replace(seq=msg.seq) == msg


@pytest.mark.parametrize("how", ["copy", "deepcopy", "pickle"])
def test_copies_keep_read_only_arrays(how: str) -> None:
    msg = HumanState(tick=3, com_pos=np.array([1.0, 2.0]), contact=np.array([True, False]))
    dup = {
        "copy": copy.copy,
        "deepcopy": copy.deepcopy,
        "pickle": lambda m: pickle.loads(pickle.dumps(m)),
    }[how](msg)
    assert dup == msg
    assert not dup.com_pos.flags.writeable and not dup.contact.flags.writeable
    assert HumanState.from_bytes(dup.to_bytes()) == msg
