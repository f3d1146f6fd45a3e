"""The wire layout of a message class, computed once when the class is declared.

``message_type`` makes a class a frozen dataclass message: it records where each field
travels (``Layout``, read by the codec in common/messages/codec.py) and gives the class a
generated ``__init__``. ``float_array`` and ``bool_array`` declare array fields.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple, TypeVar, dataclass_transform

import numpy as np

if TYPE_CHECKING:
    from common.messages.codec import Message

F8 = np.dtype("<f8")
BOOL = np.dtype("|b1")


class ArrayField(NamedTuple):
    """A float64 array field: elements ``index`` of the block."""

    name: str
    shape: tuple[int, ...]
    index: slice
    flat: bool  # 1-D: the block slice is the field, no reshape


class FlagsField(NamedTuple):
    """A bool array field, sent as a bitmask int in wire slot ``slot``."""

    name: str
    key: str  # where an instance keeps the mask, next to the array
    shape: tuple[int]
    slot: int
    arrays: tuple[np.ndarray, ...]  # mask -> the canonical read-only array
    masks: dict[bytes, int]  # bytes of a canonical array -> mask


@dataclass(frozen=True)
class Layout:
    kind: str
    fields: tuple[str, ...]  # dataclass field names, declaration order
    slots: tuple[str, ...]  # the name of every wire slot, for reasons (and tests)
    keys: tuple[str, ...]  # the instance __dict__ key of each slot after k
    types: tuple[type, ...]  # type() of every slot of a well-formed payload
    scalars: tuple[tuple[int, str, str], ...]  # (slot, name, type name) after k
    floats: tuple[int, ...]  # slots holding a float, checked finite
    dicts: tuple[int, ...]  # slots holding a dict payload
    plain: frozenset[str]  # fields that replace() can copy without rebuilding the block
    arrays: tuple[ArrayField, ...]
    array_names: tuple[str, ...]
    # (type, shape, dtype) of each array field when a message is built from float64
    # ndarrays of the right shapes, as it nearly always is
    array_signatures: tuple[tuple[type, tuple[int, ...], np.dtype], ...]
    flags: tuple[FlagsField, ...]
    size: int  # float64 elements in the block
    nbytes: int


# How a scalar type name travels: the type() msgpack gives back for it.
WIRE_TYPE: dict[str, type] = {"int": int, "float": float, "bool": bool, "str": str, "dict": dict}


def _type_name(f: dataclasses.Field) -> str:
    name = f.type if isinstance(f.type, str) else f.type.__name__
    return name.split("[")[0]


def _layout(cls: type) -> Layout:
    kind: str = cls.KIND
    slots, keys, types = ["v", "k"], [], [int, str]
    scalars, floats, dicts, plain = [], [], [], []
    arrays: list[ArrayField] = []
    flags: list[FlagsField] = []
    size = 0
    for f in dataclasses.fields(cls):
        shape = f.metadata.get("shape")
        if shape is not None and f.metadata["dtype"] == F8:
            n = math.prod(shape)
            arrays.append(ArrayField(f.name, shape, slice(size, size + n), len(shape) == 1))
            size += n
            continue
        slot = len(slots)
        slots.append(f.name)
        if shape is not None:  # bool array: a bitmask int
            if f.metadata["dtype"] != BOOL or len(shape) != 1:
                raise TypeError(f"{cls.__name__}.{f.name}: unsupported array {f.metadata}")
            table, masks = _bool_table(shape[0])
            key = f"_{f.name}_mask"
            flags.append(FlagsField(f.name, key, shape, slot, table, masks))
            keys.append(key)
            types.append(int)
            scalars.append((slot, f.name, "mask"))
            continue
        type_name = _type_name(f)
        if type_name not in WIRE_TYPE:
            raise TypeError(f"{cls.__name__}.{f.name}: unsupported type {type_name}")
        keys.append(f.name)
        types.append(WIRE_TYPE[type_name])
        scalars.append((slot, f.name, type_name))
        plain.append(f.name)
        if type_name == "float":
            floats.append(slot)
        elif type_name == "dict":
            dicts.append(slot)
    slots.append("arrays")
    keys.append("_blob")  # the block's bytes: what the arrays are views of
    types.append(bytes)
    return Layout(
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
        array_signatures=tuple((np.ndarray, a.shape, F8) for a in arrays),
        flags=tuple(flags),
        size=size,
        nbytes=size * F8.itemsize,
    )


@functools.cache
def _zero_array(shape: tuple[int, ...]) -> np.ndarray:
    """One read-only zeros array per shape, shared by every default (it cannot change)."""
    arr = np.zeros(shape, dtype=F8)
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
def message_type(cls: type[M]) -> type[M]:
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


def float_array(*shape: int) -> Any:
    zero = _zero_array(shape)
    return field(
        default_factory=lambda: zero,
        metadata={"shape": shape, "dtype": F8, "finite": True},
    )


def bool_array(n: int) -> Any:
    none = _bool_table(n)[0][0]
    return field(
        default_factory=lambda: none,
        metadata={"shape": (n,), "dtype": BOOL, "finite": False},
    )
