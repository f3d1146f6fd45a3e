"""Writing TOML: ``--print-config``, each run folder's config/<service>.toml, and settings
files turned into ``--set`` overrides (what common/config.py's loader reads back)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def toml_value(value: Any) -> str:
    """``value`` as a TOML value literal (what ``--set key=VALUE`` and files accept)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        out = ['"']
        for ch in value:
            if ch in '"\\':
                out.append("\\" + ch)
            elif ord(ch) < 0x20 or ord(ch) == 0x7F:
                out.append(f"\\u{ord(ch):04x}")
            else:
                out.append(ch)
        out.append('"')
        return "".join(out)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} as a TOML value")


def _toml_key(key: str) -> str:
    if key and all(c.isalnum() or c in "_-" for c in key):
        return key
    return toml_value(key)


def dumps_toml(data: Mapping[str, Any], header: str = "") -> str:
    """Nested mappings as a TOML document: scalars first, then one ``[table]`` per level.

    ``None`` (an unset optional key) has no TOML form: it is written as a comment, and
    loading the document leaves that key at its default (None).
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def emit(table: Mapping[str, Any], path: tuple[str, ...]) -> None:
        scalars = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)]
        tables = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
        if path and (scalars or not tables):
            if lines:
                lines.append("")
            lines.append(f"[{'.'.join(_toml_key(p) for p in path)}]")
        for key, value in scalars:
            if value is None:
                lines.append(f"# {_toml_key(key)} = (unset)")
            else:
                lines.append(f"{_toml_key(key)} = {toml_value(value)}")
        for key, value in tables:
            emit(value, (*path, key))

    emit(data, ())
    return "\n".join(lines) + "\n"


def flatten_overrides(table: Mapping[str, Any], prefix: str = "") -> list[str]:
    """A (parsed) TOML table as ``key.sub=VALUE`` overrides, in the order of the table."""
    out: list[str] = []
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out += flatten_overrides(value, f"{dotted}.")
        else:
            out.append(f"{dotted}={toml_value(value)}")
    return out
