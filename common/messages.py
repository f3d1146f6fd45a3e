"""Every message that crosses Zenoh (DESIGN section 4), and its one codec.

Messages are frozen dataclasses. On the wire each is a msgpack map: the header
``v`` (schema version), ``k`` (message kind), ``seq``, ``tick``, ``t``, then the
fields by name. Arrays travel as little-endian bytes (float64 unless the field
says otherwise). Decoding checks the version, the kind, every field's presence
and type, array shapes and finiteness; anything wrong raises ``DecodeError`` and
nothing else, so a node can count and drop a bad message in one ``except``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

import msgpack
import numpy as np

if not hasattr(msgpack, "_cmsgpack"):  # pragma: no cover - depends on the wheel
    raise ImportError(
        "msgpack is running its pure-Python fallback (msgpack._cmsgpack missing); "
        "the 1 kHz path needs the C extension: reinstall msgpack from a wheel"
    )

SCHEMA_VERSION = 1

# Side indices used in every per-foot array, here and in common/robot.py.
LEFT = 0
RIGHT = 1
SIDES = ("left", "right")

# Contact point order in every per-contact array: (left toe, left heel, right toe, right heel).
CONTACT_POINTS = ("left_toe", "left_heel", "right_toe", "right_heel")

NQ = 17  # free joint (7) + 5 joints per leg
NV = 16
NU = 10  # 5 motors per leg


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


@dataclass(frozen=True, eq=False)
class Message:
    """Header common to every message."""

    KIND: ClassVar[str] = "message"
    _SPEC: ClassVar[tuple[tuple[str, Any, dict], ...]] = ()

    seq: int = 0
    tick: int = -1
    t: float = 0.0

    @classmethod
    def _spec(cls) -> tuple[tuple[str, Any, dict], ...]:
        spec = cls.__dict__.get("_SPEC_CACHE")
        if spec is None:
            spec = tuple((f.name, f.type, dict(f.metadata)) for f in dataclasses.fields(cls))
            cls._SPEC_CACHE = spec
        return spec

    def __post_init__(self) -> None:
        for name, _type, meta in self._spec():
            if "shape" not in meta:
                continue
            value = getattr(self, name)
            arr = np.asarray(value, dtype=meta["dtype"])
            if arr.shape != meta["shape"]:
                raise ValueError(f"{self.KIND}.{name}: shape {arr.shape}, expected {meta['shape']}")
            if arr is value and arr.flags.writeable:
                arr = arr.copy()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    # -- codec ---------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        out: dict[str, Any] = {"v": SCHEMA_VERSION, "k": self.KIND}
        for name, _type, meta in self._spec():
            value = getattr(self, name)
            if "shape" in meta:
                out[name] = value.tobytes()
            else:
                out[name] = value
        return msgpack.packb(out, use_bin_type=True)

    @classmethod
    def _plan(cls) -> tuple[tuple[str, str, Any], ...]:
        """Per-field decode steps, computed once per class."""
        plan = cls.__dict__.get("_PLAN_CACHE")
        if plan is None:
            steps = []
            for name, typ, meta in cls._spec():
                if "shape" in meta:
                    dtype = meta["dtype"]
                    nbytes = math.prod(meta["shape"]) * dtype.itemsize
                    check = meta["finite"] and dtype.kind == "f"
                    steps.append((name, "array", (meta["shape"], dtype, nbytes, check)))
                else:
                    type_name = typ if isinstance(typ, str) else typ.__name__
                    type_name = type_name.split("[")[0]
                    if type_name not in _SCALAR_TYPES:
                        raise TypeError(f"{cls.__name__}.{name}: unsupported type {type_name}")
                    steps.append((name, type_name, _SCALAR_TYPES[type_name]))
            plan = tuple(steps)
            cls._PLAN_CACHE = plan
        return plan

    @classmethod
    def from_bytes(cls, payload: bytes | bytearray | memoryview) -> Self:
        try:
            raw = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception as exc:  # msgpack raises several types; fold them into one
            raise DecodeError(f"{cls.KIND}: not msgpack ({type(exc).__name__}: {exc})") from None
        if not isinstance(raw, dict):
            raise DecodeError(f"{cls.KIND}: payload is not a map")
        version = raw.get("v")
        if version != SCHEMA_VERSION:
            raise DecodeError(f"{cls.KIND}: schema version {version!r}, expected {SCHEMA_VERSION}")
        if raw.get("k") != cls.KIND:
            raise DecodeError(f"{cls.KIND}: message kind {raw.get('k')!r}")
        obj = cls.__new__(cls)
        setattr_ = object.__setattr__
        kind = cls.KIND
        for name, how, arg in cls._plan():
            try:
                value = raw[name]
            except KeyError:
                raise DecodeError(f"{kind}: missing field {name!r}") from None
            if how == "array":
                shape, dtype, nbytes, check = arg
                if type(value) is not bytes:
                    raise DecodeError(
                        f"{kind}.{name}: expected array bytes, got {type(value).__name__}"
                    )
                if len(value) != nbytes:
                    raise DecodeError(
                        f"{kind}.{name}: {len(value)} bytes, expected {nbytes} for {shape}"
                    )
                arr = np.frombuffer(value, dtype=dtype).reshape(shape)
                if check and not np.isfinite(arr).all():
                    raise DecodeError(f"{kind}.{name}: non-finite value")
                setattr_(obj, name, arr)
            else:
                setattr_(obj, name, _check_scalar(kind, name, how, arg, value))
        return obj

    # -- comparison (arrays compare element-wise, NaN never appears) -----------------
    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for name, _type, meta in self._spec():
            a, b = getattr(self, name), getattr(other, name)
            if "shape" in meta:
                if not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def replace(self, **changes: Any) -> Self:
        return dataclasses.replace(self, **changes)


_SCALAR_TYPES: dict[str, tuple[type, ...]] = {
    "int": (int,),
    "float": (float, int),
    "bool": (bool,),
    "str": (str,),
    "dict": (dict,),
}


def _check_scalar(kind: str, name: str, type_name: str, allowed: tuple, value: Any) -> Any:
    if type_name != "bool" and isinstance(value, bool):
        raise DecodeError(f"{kind}.{name}: expected {type_name}, got bool")
    if not isinstance(value, allowed):
        raise DecodeError(f"{kind}.{name}: expected {type_name}, got {type(value).__name__}")
    if type_name == "float":
        value = float(value)
        if not math.isfinite(value):
            raise DecodeError(f"{kind}.{name}: non-finite value")
    elif type_name == "dict":
        _check_payload(kind, name, value)
    return value


def _check_payload(kind: str, name: str, value: dict) -> None:
    for key, item in value.items():
        if not isinstance(key, str):
            raise DecodeError(f"{kind}.{name}: key {key!r} is not a string")
        if isinstance(item, float) and not math.isfinite(item):
            raise DecodeError(f"{kind}.{name}[{key!r}]: non-finite value")
        if isinstance(item, dict):
            _check_payload(kind, f"{name}.{key}", item)


def _zeros(*shape: int) -> Any:
    return field(
        default_factory=lambda: np.zeros(shape),
        metadata={"shape": shape, "dtype": np.dtype("<f8"), "finite": True},
    )


def _bools(n: int) -> Any:
    return field(
        default_factory=lambda: np.zeros(n, dtype=bool),
        metadata={"shape": (n,), "dtype": np.dtype("|b1"), "finite": False},
    )


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
class HapticCommand(Message):
    """Force to apply on the pilot's torso [N] (x sagittal, y frontal)."""

    KIND: ClassVar[str] = "HapticCommand"

    force: np.ndarray = _zeros(2)
    limits: np.ndarray = _zeros(2)
    flags: int = 0  # HapticFlags


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
class MotorCommand(Message):
    """Ten motor torques [N m] at the motor output shaft (after the gearbox)."""

    KIND: ClassVar[str] = "MotorCommand"

    torque: np.ndarray = _zeros(NU)
    state_tick: int = -1  # tick of the RobotState this answers
    mode: int = ControlMode.TORQUE


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
class Event(Message):
    """Something that happened once: kind in EVENT_KINDS, payload of plain values."""

    KIND: ClassVar[str] = "Event"

    kind: str = "info"
    source: str = ""
    payload: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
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
    try:
        kind = msgpack.unpackb(payload, raw=False).get("k")
    except Exception as exc:
        raise DecodeError(f"not a message ({type(exc).__name__})") from None
    cls = BY_KIND.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise DecodeError(f"unknown message kind {kind!r}")
    return cls.from_bytes(payload)


def to_jsonable(msg: Message) -> dict[str, Any]:
    """Plain-JSON view of a message (arrays become nested lists)."""
    out: dict[str, Any] = {"k": msg.KIND}
    for name, _type, meta in msg._spec():
        value = getattr(msg, name)
        out[name] = value.tolist() if "shape" in meta else value
    return out
