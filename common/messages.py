"""Every message that crosses Zenoh (DESIGN section 4), and its one codec.

Messages are frozen dataclasses. On the wire each is one msgpack array::

    [v, k, seq, tick, t, <other scalar fields>..., <array block>]

``v`` is the schema version and ``k`` the message kind; then come the scalar fields
(int, float, bool, str, dict) in declaration order. Every float array field of the
message travels in ONE block of little-endian float64 bytes, the fields back to back
in declaration order, each in C order. A bool array field (a few contact flags) is a
scalar slot holding a bitmask int, bit i = element i, like the ``*Flags`` fields.

Decoding checks the version, the kind, the number of slots, every slot's type, the
block's length and the finiteness of every float; anything wrong raises
``DecodeError`` (naming the field) and nothing else, so a node can count and drop a
bad message in one ``except``. The array fields of a decoded message are read-only
views into the one block; a constructed message copies its arrays into its own
read-only block, so every message's arrays are immutable and ``to_bytes`` sends the
block as it is.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import operator
import threading
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple, Self, TypeVar, dataclass_transform

import msgpack
import numpy as np

if not hasattr(msgpack, "_cmsgpack"):  # pragma: no cover - depends on the wheel
    raise ImportError(
        "msgpack is running its pure-Python fallback (msgpack._cmsgpack missing); "
        "the 1 kHz path needs the C extension: reinstall msgpack from a wheel"
    )

# 2: one msgpack array per message, all float arrays in one block (1: a map by name).
SCHEMA_VERSION = 2

# Side indices used in every per-foot array, here and in common/robot.py.
LEFT = 0
RIGHT = 1
SIDES = ("left", "right")

# Contact point order in every per-contact array: (left toe, left heel, right toe, right heel).
CONTACT_POINTS = ("left_toe", "left_heel", "right_toe", "right_heel")

NQ = 17  # free joint (7) + 5 joints per leg
NV = 16
NU = 10  # 5 motors per leg

_F8 = np.dtype("<f8")
_BOOL = np.dtype("|b1")


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type (the reason says why)."""


class Phase:
    """Walking phase in Reference (an int on the wire)."""

    DSP = 0
    SSP = 1


class ControlMode:
    """What a MotorCommand asks of the simulator's motors."""

    TORQUE = 0  # apply the torques
    DAMPING = 1  # safe state: joint damping only, torques ignored
    ZERO = 2  # motors off


class HapticFlags:
    ESTOP = 1 << 0
    STALE = 1 << 1
    FAULT = 1 << 2
    SHUTDOWN = 1 << 3


class ReferenceFlags:
    STANDSTILL = 1 << 0  # pilot data stale: bringing the robot to rest
    PILOT_STALE = 1 << 1
    ROBOT_STALE = 1 << 2
    STANDBY = 1 << 3  # not engaged: the robot is held standing (DESIGN 5, engagement)


# ----------------------------------------------------------------------------------------
# Wire layout, computed once per message class
# ----------------------------------------------------------------------------------------
class _ArrayField(NamedTuple):
    """A float64 array field: elements ``index`` of the block."""

    name: str
    shape: tuple[int, ...]
    index: slice
    flat: bool  # 1-D: the block slice is the field, no reshape


class _FlagsField(NamedTuple):
    """A bool array field, sent as a bitmask int in wire slot ``slot``."""

    name: str
    key: str  # where an instance keeps the mask, next to the array
    shape: tuple[int]
    slot: int
    arrays: tuple[np.ndarray, ...]  # mask -> the canonical read-only array
    masks: dict[bytes, int]  # bytes of a canonical array -> mask


@dataclass(frozen=True)
class _Layout:
    kind: str
    fields: tuple[str, ...]  # dataclass field names, declaration order
    slots: tuple[str, ...]  # the name of every wire slot, for reasons (and tests)
    keys: tuple[str, ...]  # the instance __dict__ key of each slot after k
    types: tuple[type, ...]  # type() of every slot of a well-formed payload
    scalars: tuple[tuple[int, str, str], ...]  # (slot, name, type name) after k
    floats: tuple[int, ...]  # slots holding a float, checked finite
    dicts: tuple[int, ...]  # slots holding a dict payload
    plain: frozenset[str]  # fields that replace() can copy without rebuilding the block
    arrays: tuple[_ArrayField, ...]
    array_names: tuple[str, ...]
    # (type, shape, dtype) of each array field when a message is built from float64
    # ndarrays of the right shapes, as it nearly always is
    array_signatures: tuple[tuple[type, tuple[int, ...], np.dtype], ...]
    flags: tuple[_FlagsField, ...]
    size: int  # float64 elements in the block
    nbytes: int


# How a scalar type name travels: the type() msgpack gives back for it.
_WIRE_TYPE: dict[str, type] = {"int": int, "float": float, "bool": bool, "str": str, "dict": dict}


def _type_name(f: dataclasses.Field) -> str:
    name = f.type if isinstance(f.type, str) else f.type.__name__
    return name.split("[")[0]


def _layout(cls: type) -> _Layout:
    kind: str = cls.KIND
    slots, keys, types = ["v", "k"], [], [int, str]
    scalars, floats, dicts, plain = [], [], [], []
    arrays: list[_ArrayField] = []
    flags: list[_FlagsField] = []
    size = 0
    for f in dataclasses.fields(cls):
        shape = f.metadata.get("shape")
        if shape is not None and f.metadata["dtype"] == _F8:
            n = math.prod(shape)
            arrays.append(_ArrayField(f.name, shape, slice(size, size + n), len(shape) == 1))
            size += n
            continue
        slot = len(slots)
        slots.append(f.name)
        if shape is not None:  # bool array: a bitmask int
            if f.metadata["dtype"] != _BOOL or len(shape) != 1:
                raise TypeError(f"{cls.__name__}.{f.name}: unsupported array {f.metadata}")
            table, masks = _bool_table(shape[0])
            key = f"_{f.name}_mask"
            flags.append(_FlagsField(f.name, key, shape, slot, table, masks))
            keys.append(key)
            types.append(int)
            scalars.append((slot, f.name, "mask"))
            continue
        type_name = _type_name(f)
        if type_name not in _WIRE_TYPE:
            raise TypeError(f"{cls.__name__}.{f.name}: unsupported type {type_name}")
        keys.append(f.name)
        types.append(_WIRE_TYPE[type_name])
        scalars.append((slot, f.name, type_name))
        plain.append(f.name)
        if type_name == "float":
            floats.append(slot)
        elif type_name == "dict":
            dicts.append(slot)
    slots.append("arrays")
    keys.append("_blob")  # the block's bytes: what the arrays are views of
    types.append(bytes)
    return _Layout(
        kind=kind,
        fields=tuple(f.name for f in dataclasses.fields(cls)),
        slots=tuple(slots),
        keys=tuple(keys),
        types=tuple(types),
        scalars=tuple(scalars),
        floats=tuple(floats),
        dicts=tuple(dicts),
        plain=frozenset(plain),
        arrays=tuple(arrays),
        array_names=tuple(a.name for a in arrays),
        array_signatures=tuple((np.ndarray, a.shape, _F8) for a in arrays),
        flags=tuple(flags),
        size=size,
        nbytes=size * _F8.itemsize,
    )


@functools.cache
def _zero_array(shape: tuple[int, ...]) -> np.ndarray:
    """One read-only zeros array per shape, shared by every default (it cannot change)."""
    arr = np.zeros(shape, dtype=_F8)
    arr.flags.writeable = False
    return arr


@functools.cache
def _bool_table(n: int) -> tuple[tuple[np.ndarray, ...], dict[bytes, int]]:
    """Every value of an n-flag array as a shared read-only array, and its mask by bytes."""
    arrays = []
    for mask in range(1 << n):
        arr = np.array([(mask >> i) & 1 for i in range(n)], dtype=bool)
        arr.flags.writeable = False
        arrays.append(arr)
    return tuple(arrays), {arr.tobytes(): mask for mask, arr in enumerate(arrays)}


M = TypeVar("M", bound="Message")


@dataclass_transform(frozen_default=True, eq_default=False, field_specifiers=(field,))
def _message(cls: type[M]) -> type[M]:
    """Make ``cls`` a frozen dataclass message with its wire layout and a fast __init__."""
    cls = dataclass(frozen=True, eq=False, init=False)(cls)
    cls._LAYOUT = _layout(cls)
    cls.__init__ = _make_init(cls)
    return cls


def _make_init(cls: type) -> Any:
    """The dataclass __init__ (same parameters and defaults), writing __dict__ directly.

    A frozen dataclass's own __init__ sets each field through object.__setattr__, which
    costs about 1 us for a RobotState: a large part of building a message every tick.
    Generated from source like the dataclass one, so it takes positional arguments too.
    """
    env: dict[str, Any] = {"_NO_VALUE": _NO_VALUE}
    params, body = [], ["    d = self.__dict__"]
    for f in dataclasses.fields(cls):
        param, lines = _init_field(f, env)
        params.append(param)
        body.extend(lines)
    body.append("    self._own_arrays()")
    exec("\n".join([f"def __init__(self, {', '.join(params)}) -> None:", *body]), env)
    init = env["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    return init


def _init_field(f: dataclasses.Field, env: dict[str, Any]) -> tuple[str, list[str]]:
    """The __init__ parameter and body lines of field ``f`` (its default goes in ``env``)."""
    store = f"    d[{f.name!r}] = {f.name}"
    if f.default_factory is not dataclasses.MISSING:
        default = f.default_factory()
        if not (isinstance(default, np.ndarray) and not default.flags.writeable):
            env[f"_factory_{f.name}"] = f.default_factory  # a dict: a new one each time
            make = [f"    if {f.name} is _NO_VALUE:", f"        {f.name} = _factory_{f.name}()"]
            return f"{f.name}=_NO_VALUE", [*make, store]
        # else a read-only array, which cannot change: one object serves every instance
    elif f.default is dataclasses.MISSING:
        return f.name, [store]
    else:
        default = f.default
    env[f"_default_{f.name}"] = default
    return f"{f.name}=_default_{f.name}", [store]


class _Factory:
    """The default of a parameter whose field has a default factory (shown as <factory>)."""

    def __repr__(self) -> str:
        return "<factory>"


_NO_VALUE: Any = _Factory()


# A Packer keeps an internal buffer, so one per thread; msgpack.packb would build one per
# call, which is a third of the cost of encoding a small message.
_packers = threading.local()


def _pack(wire: list) -> bytes:
    try:
        packer = _packers.packer
    except AttributeError:
        packer = _packers.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(wire)


# ----------------------------------------------------------------------------------------
# Messages
# ----------------------------------------------------------------------------------------
@_message
class Message:
    """Header common to every message."""

    KIND: ClassVar[str] = "message"
    _LAYOUT: ClassVar[_Layout]

    seq: int = 0
    tick: int = -1
    t: float = 0.0

    def _own_arrays(self) -> None:
        """Copy the array fields into one read-only block; the fields become views of it."""
        lay = self._LAYOUT
        d = self.__dict__
        if lay.arrays:
            values = list(map(d.__getitem__, lay.array_names))
            if not _usual_arrays(lay, values):
                values = [_float64(lay.kind, a, v) for a, v in zip(lay.arrays, values, strict=True)]
            # Joined bytes rather than np.concatenate: cheaper, the bytes are what to_bytes
            # sends, and an array over them is read-only, like a decoded block.
            blob = b"".join(map(np.ndarray.tobytes, values))
            _set_views(d, lay, np.frombuffer(blob, _F8))
        else:
            blob = b""
        d["_blob"] = blob
        for fl in lay.flags:
            _set_flags(d, lay, fl, d[fl.name])

    # -- codec ---------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        d = self.__dict__
        lay = self._LAYOUT
        return _pack([SCHEMA_VERSION, lay.kind, *map(d.__getitem__, lay.keys)])

    @classmethod
    def from_bytes(cls, payload: bytes | bytearray | memoryview) -> Self:
        return cls._from_wire(_unpack(cls._LAYOUT.kind, payload))

    @classmethod
    def _from_wire(cls, wire: Any) -> Self:
        """A message from an unpacked payload; DecodeError unless every check passes."""
        lay = cls._LAYOUT
        if not (
            type(wire) is list
            and tuple(map(type, wire)) == lay.types  # so also the number of slots
            and wire[0] == SCHEMA_VERSION
            and wire[1] == lay.kind
        ):
            _diagnose(lay, wire)  # raises, or makes a float field sent as an int a float
        for i in lay.floats:
            if not math.isfinite(wire[i]):
                raise DecodeError(f"{lay.kind}.{lay.slots[i]}: non-finite value")
        for i in lay.dicts:
            _check_payload(lay.kind, lay.slots[i], wire[i])
        blob = wire[-1]
        if len(blob) != lay.nbytes:
            raise DecodeError(f"{lay.kind}.arrays: {len(blob)} bytes, expected {lay.nbytes}")
        obj = cls.__new__(cls)
        d = obj.__dict__
        d.update(zip(lay.keys, wire[2:], strict=False))  # same length: checked above
        for fl in lay.flags:
            mask = wire[fl.slot]
            if not 0 <= mask < len(fl.arrays):
                raise DecodeError(f"{lay.kind}.{fl.name}: mask {mask} out of range")
            d[fl.name] = fl.arrays[mask]
        if lay.arrays:
            block = np.frombuffer(blob, _F8)  # read-only: the bytes are immutable
            # One check over the whole block; count_nonzero costs a third of .all().
            if np.count_nonzero(np.isfinite(block)) != lay.size:
                _raise_non_finite(lay, block)
            _set_views(d, lay, block)
        return obj

    # -- comparison (arrays compare element-wise, NaN never appears) -----------------
    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        a, b = self.__dict__, other.__dict__
        if not all(a[k] == b[k] for k in self._LAYOUT.keys[:-1]):
            return False
        return a["_blob"] == b["_blob"] or np.array_equal(  # -0.0 == 0.0
            np.frombuffer(a["_blob"], _F8), np.frombuffer(b["_blob"], _F8)
        )

    __hash__ = None  # type: ignore[assignment]

    def replace(self, **changes: Any) -> Self:
        if changes.keys() <= self._LAYOUT.plain:
            # Only scalars change: share the immutable block bytes and their views.
            new = object.__new__(type(self))
            new.__dict__.update(self.__dict__)
            new.__dict__.update(changes)
            return new
        return dataclasses.replace(self, **changes)

    def __reduce__(self) -> tuple[type[Self], tuple[Any, ...]]:
        # Copies and pickles are rebuilt by the constructor, so their arrays are views of
        # their own read-only block (deepcopy of the __dict__ would make writable copies).
        return type(self), tuple(map(self.__dict__.__getitem__, self._LAYOUT.fields))


_SIGNATURE = operator.attrgetter("__class__", "shape", "dtype")


def _usual_arrays(lay: _Layout, values: list[Any]) -> bool:
    """Whether every value is a float64 ndarray of its field's shape, checked in bulk."""
    try:
        return tuple(map(_SIGNATURE, values)) == lay.array_signatures
    except AttributeError:  # a list, a number...
        return False


def _float64(kind: str, a: _ArrayField, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=_F8)
    if arr.shape != a.shape:
        raise ValueError(f"{kind}.{a.name}: shape {arr.shape}, expected {a.shape}")
    return arr


def _set_views(d: dict[str, Any], lay: _Layout, block: np.ndarray) -> None:
    """Make each array field a view of the (read-only) block."""
    for name, shape, index, flat in lay.arrays:
        d[name] = block[index] if flat else block[index].reshape(shape)


def _set_flags(d: dict[str, Any], lay: _Layout, fl: _FlagsField, value: Any) -> None:
    arr = np.asarray(value, dtype=bool)
    if arr.shape != fl.shape:
        raise ValueError(f"{lay.kind}.{fl.name}: shape {arr.shape}, expected {fl.shape}")
    mask = fl.masks.get(arr.tobytes())
    if mask is None:  # a bool view of bytes other than 0 and 1
        mask = sum(1 << i for i, flag in enumerate(arr.tolist()) if flag)
    d[fl.name] = fl.arrays[mask]
    d[fl.key] = mask


# ----------------------------------------------------------------------------------------
# Decoding: the slow paths that name what is wrong
# ----------------------------------------------------------------------------------------
def _unpack(kind: str, payload: bytes | bytearray | memoryview) -> Any:
    try:
        return msgpack.unpackb(payload)
    except Exception as exc:  # msgpack raises several types; fold them into one
        raise DecodeError(f"{kind}: not msgpack ({type(exc).__name__}: {exc})") from None


def _diagnose(lay: _Layout, wire: Any) -> None:
    """Raise DecodeError for the first defect of ``wire``; return if there is none.

    The only tolerated difference from the fast path's expectations is an int in a float
    field (a message built with ``t=0``): it becomes a float here, in ``wire``.
    """
    kind = lay.kind
    if type(wire) is not list or not wire:
        version = wire.get("v") if type(wire) is dict else None
        if version is not None:
            raise DecodeError(f"{kind}: schema version {version!r}, expected {SCHEMA_VERSION}")
        raise DecodeError(f"{kind}: payload is not a message array")
    if type(wire[0]) is not int or wire[0] != SCHEMA_VERSION:
        raise DecodeError(f"{kind}: schema version {wire[0]!r}, expected {SCHEMA_VERSION}")
    if len(wire) < 2 or wire[1] != kind:
        raise DecodeError(f"{kind}: message kind {wire[1] if len(wire) > 1 else None!r}")
    if len(wire) < len(lay.slots):
        raise DecodeError(f"{kind}: missing field {lay.slots[len(wire)]!r}")
    if len(wire) > len(lay.slots):
        raise DecodeError(f"{kind}: {len(wire)} slots, expected {len(lay.slots)}")
    for slot, name, type_name in lay.scalars:
        value = wire[slot]
        if type(value) is _WIRE_TYPE.get(type_name, int):
            continue
        if type_name == "float" and type(value) is int:
            wire[slot] = float(value)
            continue
        expected = "int mask" if type_name == "mask" else type_name
        raise DecodeError(f"{kind}.{name}: expected {expected}, got {type(value).__name__}")
    if type(wire[-1]) is not bytes:
        raise DecodeError(f"{kind}.arrays: expected array bytes, got {type(wire[-1]).__name__}")


def _raise_non_finite(lay: _Layout, block: np.ndarray) -> None:
    for a in lay.arrays:
        if not np.isfinite(block[a.index]).all():
            raise DecodeError(f"{lay.kind}.{a.name}: non-finite value")
    raise DecodeError(f"{lay.kind}.arrays: non-finite value")  # pragma: no cover


_MAX_PAYLOAD_DEPTH = 16  # far below the recursion limit, far above any real payload


def _check_payload(kind: str, name: str, value: dict | list, depth: int = 0) -> None:
    """A dict or list payload: string keys, finite floats, all the way down."""
    if depth > _MAX_PAYLOAD_DEPTH:
        raise DecodeError(f"{kind}.{name}: nested too deep")
    is_dict = type(value) is dict
    for key, item in value.items() if is_dict else enumerate(value):
        if is_dict and type(key) is not str:
            raise DecodeError(f"{kind}.{name}: key {key!r} is not a string")
        if type(item) is float and not math.isfinite(item):
            raise DecodeError(f"{kind}.{name}[{key!r}]: non-finite value")
        if type(item) in (dict, list):
            _check_payload(kind, f"{name}.{key}", item, depth + 1)


# ----------------------------------------------------------------------------------------
# The message types
# ----------------------------------------------------------------------------------------
def _zeros(*shape: int) -> Any:
    zero = _zero_array(shape)
    return field(
        default_factory=lambda: zero,
        metadata={"shape": shape, "dtype": _F8, "finite": True},
    )


def _bools(n: int) -> Any:
    none = _bool_table(n)[0][0]
    return field(
        default_factory=lambda: none,
        metadata={"shape": (n,), "dtype": _BOOL, "finite": False},
    )


@_message
class HumanState(Message):
    """The pilot, as the HMI measures it (HMI frame, metres, seconds)."""

    KIND: ClassVar[str] = "HumanState"

    com_pos: np.ndarray = _zeros(2)  # x (sagittal, along the HMI), y (frontal)
    com_vel: np.ndarray = _zeros(2)
    cop: np.ndarray = _zeros(2)
    torso_rpy: np.ndarray = _zeros(3)
    foot_pos: np.ndarray = _zeros(2, 3)  # rows LEFT, RIGHT
    foot_vel: np.ndarray = _zeros(2, 3)
    wrench: np.ndarray = _zeros(6)  # force plate: fx, fy, fz, mx, my, mz
    contact: np.ndarray = _bools(2)  # LEFT, RIGHT foot on the ground
    source_seq: int = 0  # the cRIO packet's own sequence number
    crio_time: float = 0.0


@_message
class HapticCommand(Message):
    """Force to apply on the pilot's torso [N] (x sagittal, y frontal)."""

    KIND: ClassVar[str] = "HapticCommand"

    force: np.ndarray = _zeros(2)
    limits: np.ndarray = _zeros(2)
    flags: int = 0  # HapticFlags


@_message
class Reference(Message):
    """The robot 2D LIP reference for one tick, plus the HWR it came from (world frame)."""

    KIND: ClassVar[str] = "Reference"

    phase: int = Phase.DSP
    stance: int = LEFT  # stance side in SSP; in DSP the leading (newest) stance foot
    s: float = 0.0  # progress in the current phase, 0..1
    step_index: int = 0
    hwr_state: np.ndarray = _zeros(2)  # HWR sagittal (x, xdot), relative to its stance foot
    hwr_target: np.ndarray = _zeros(2)  # target pre-impact state x* (Eq. 4)
    com_pos: np.ndarray = _zeros(3)  # desired robot CoM
    com_vel: np.ndarray = _zeros(3)
    cop: np.ndarray = _zeros(2)
    force_ff: np.ndarray = _zeros(2)  # desired horizontal force on the robot CoM [N]
    torso_rpy: np.ndarray = _zeros(3)
    foothold: np.ndarray = _zeros(2)  # next swing-foot touchdown x, y
    t_ssp: float = 0.25
    t_dsp: float = 0.075
    z_cl: float = 0.06
    flags: int = 0  # ReferenceFlags


@_message
class RobotState(Message):
    """The simulated robot after a physics step (world frame)."""

    KIND: ClassVar[str] = "RobotState"

    qpos: np.ndarray = _zeros(NQ)
    qvel: np.ndarray = _zeros(NV)
    motor_torque: np.ndarray = _zeros(NU)  # applied at the motor output, after the motor model
    contact_force: np.ndarray = _zeros(4, 3)  # CONTACT_POINTS order
    com_pos: np.ndarray = _zeros(3)
    com_vel: np.ndarray = _zeros(3)
    foot_pos: np.ndarray = _zeros(2, 3)  # foot centres, rows LEFT, RIGHT
    foot_quat: np.ndarray = _zeros(2, 4)  # w, x, y, z
    fallen: bool = False


@_message
class MotorCommand(Message):
    """Ten motor torques [N m] at the motor output shaft (after the gearbox)."""

    KIND: ClassVar[str] = "MotorCommand"

    torque: np.ndarray = _zeros(NU)
    state_tick: int = -1  # tick of the RobotState this answers
    mode: int = ControlMode.TORQUE


@_message
class ControllerStatus(Message):
    KIND: ClassVar[str] = "ControllerStatus"

    qp_status: int = 0  # 0 solved, 1 reused last solution, 2 failed
    qp_iterations: int = 0
    qp_solve_time: float = 0.0  # seconds
    wrench_desired: np.ndarray = _zeros(6)
    wrench_achieved: np.ndarray = _zeros(6)
    contact_schedule: np.ndarray = _bools(4)  # CONTACT_POINTS in the QP this tick
    tick_compute_time: float = 0.0  # seconds
    state: str = "stand"  # walking state machine
    # torso.law = "cop_limited": the CoP the torso PD's wrench needed and the one sent to
    # the QP (world x, y), and whether the wrench was projected (CoP clamped, force limited);
    # zeros and False with torso.law = "paper_pd" (nothing is projected)
    cop_desired: np.ndarray = _zeros(2)
    cop: np.ndarray = _zeros(2)
    balance_saturated: bool = False
    # recovery step: how far the controller moved the swing foothold from the Reference's
    # (world x, y; zero when it did not)
    foothold_shift: np.ndarray = _zeros(2)


@_message
class Event(Message):
    """Something that happened once: kind in EVENT_KINDS, payload of plain values."""

    KIND: ClassVar[str] = "Event"

    kind: str = "info"
    source: str = ""
    payload: dict = field(default_factory=dict)


@_message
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

MESSAGE_TYPES: tuple[type[Message], ...] = (
    HumanState,
    HapticCommand,
    Reference,
    RobotState,
    MotorCommand,
    ControllerStatus,
    Event,
    Health,
)
BY_KIND: dict[str, type[Message]] = {cls.KIND: cls for cls in MESSAGE_TYPES}


def decode_any(payload: bytes | bytearray | memoryview) -> Message:
    """Decode a message whose type is not known in advance (recorder, tools)."""
    wire = _unpack("message", payload)
    kind = wire[1] if type(wire) is list and len(wire) > 1 else None
    cls = BY_KIND.get(kind) if type(kind) is str else None
    if cls is None:
        if type(wire) is dict:  # another schema version's map
            raise DecodeError(f"schema version {wire.get('v')!r}, expected {SCHEMA_VERSION}")
        raise DecodeError(f"unknown message kind {kind!r}")
    return cls._from_wire(wire)


def to_jsonable(msg: Message) -> dict[str, Any]:
    """Plain-JSON view of a message (arrays become nested lists)."""
    out: dict[str, Any] = {"k": msg.KIND}
    for name in msg._LAYOUT.fields:
        value = getattr(msg, name)
        out[name] = value.tolist() if isinstance(value, np.ndarray) else value
    return out
