"""The one codec of every message that crosses Zenoh (DESIGN section 4): the base class.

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
import math
import operator
import threading
from typing import Any, ClassVar, Self

import msgpack
import numpy as np

from common.messages.layout import (
    F8,
    WIRE_TYPE,
    ArrayField,
    FlagsField,
    Layout,
    message_type,
)

if not hasattr(msgpack, "_cmsgpack"):  # pragma: no cover - depends on the wheel
    raise ImportError(
        "msgpack is running its pure-Python fallback (msgpack._cmsgpack missing); "
        "the 1 kHz path needs the C extension: reinstall msgpack from a wheel"
    )

# 2: one msgpack array per message, all float arrays in one block (1: a map by name).
SCHEMA_VERSION = 2


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type (the reason says why)."""


# A Packer keeps an internal buffer, so one per thread; msgpack.packb would build one per
# call, which is a third of the cost of encoding a small message.
_packers = threading.local()


def _pack(wire: list) -> bytes:
    try:
        packer = _packers.packer
    except AttributeError:
        packer = _packers.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(wire)


@message_type
class Message:
    """Header common to every message."""

    KIND: ClassVar[str] = "message"
    _LAYOUT: ClassVar[Layout]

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
            _set_views(d, lay, np.frombuffer(blob, F8))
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
        return cls._from_wire(unpack(cls._LAYOUT.kind, payload))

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
            block = np.frombuffer(blob, F8)  # read-only: the bytes are immutable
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
            np.frombuffer(a["_blob"], F8), np.frombuffer(b["_blob"], F8)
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


def _usual_arrays(lay: Layout, values: list[Any]) -> bool:
    """Whether every value is a float64 ndarray of its field's shape, checked in bulk."""
    try:
        return tuple(map(_SIGNATURE, values)) == lay.array_signatures
    except AttributeError:  # a list, a number...
        return False


def _float64(kind: str, a: ArrayField, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=F8)
    if arr.shape != a.shape:
        raise ValueError(f"{kind}.{a.name}: shape {arr.shape}, expected {a.shape}")
    return arr


def _set_views(d: dict[str, Any], lay: Layout, block: np.ndarray) -> None:
    """Make each array field a view of the (read-only) block."""
    for name, shape, index, flat in lay.arrays:
        d[name] = block[index] if flat else block[index].reshape(shape)


def _set_flags(d: dict[str, Any], lay: Layout, fl: FlagsField, value: Any) -> None:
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
def unpack(kind: str, payload: bytes | bytearray | memoryview) -> Any:
    try:
        return msgpack.unpackb(payload)
    except Exception as exc:  # msgpack raises several types; fold them into one
        raise DecodeError(f"{kind}: not msgpack ({type(exc).__name__}: {exc})") from None


def _diagnose(lay: Layout, wire: Any) -> None:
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
        if type(value) is WIRE_TYPE.get(type_name, int):
            continue
        if type_name == "float" and type(value) is int:
            wire[slot] = float(value)
            continue
        expected = "int mask" if type_name == "mask" else type_name
        raise DecodeError(f"{kind}.{name}: expected {expected}, got {type(value).__name__}")
    if type(wire[-1]) is not bytes:
        raise DecodeError(f"{kind}.arrays: expected array bytes, got {type(wire[-1]).__name__}")


def _raise_non_finite(lay: Layout, block: np.ndarray) -> None:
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
