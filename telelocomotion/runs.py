"""A run folder as numpy tables: one structured array per recorded topic, plus the run's
record (run.json), each service's resolved config and the report's metrics.

Tables come from the recorded messages (common/recording.py reads them; the Foxglove
channels are left out). Each has the message's fields, arrays with their shape
(``robot/state["qpos"]`` is (n, 17)), and ``recv_ns``, the recorder's wall-clock receive
time. Rows of the 1 kHz streams are in tick order (``t`` = tick * 1 ms, sim time); events
and health in the order they arrived.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.keys import Keys
from common.messages import BY_KIND, Message
from common.recording import read_records

SESSION = "session.mcap"
_SCALAR_DTYPE = {"int": np.int64, "float": np.float64, "bool": np.bool_, "str": object}
_ARRIVAL_ORDER = ("Event", "Health")  # not ticked streams: kept as received


def message_dtype(cls: type[Message]) -> np.dtype:
    """The table row of a message kind: its fields (arrays with their shape) and recv_ns."""
    cols: list[tuple[Any, ...]] = []
    for f in dataclasses.fields(cls):
        shape = f.metadata.get("shape")
        if shape is not None:
            cols.append((f.name, f.metadata["dtype"], shape))
        else:
            cols.append((f.name, _SCALAR_DTYPE.get(str(f.type).split("[")[0], object)))
    cols.append(("recv_ns", np.int64))
    return np.dtype(cols)


def _table(kind: str, rows: list[dict[str, Any]]) -> np.ndarray:
    dtype = message_dtype(BY_KIND[kind])
    table = np.empty(len(rows), dtype=dtype)
    for name in dtype.names:
        values = [r[name] for r in rows]
        if dtype[name].hasobject:
            table[name] = np.array([*values, None], dtype=object)[:-1]  # dicts stay whole
        else:
            table[name] = np.asarray(values, dtype=dtype[name].base)
    if kind not in _ARRIVAL_ORDER:
        table = table[np.argsort(table["tick"], kind="stable")]
    return table


@dataclass
class Run:
    """One run folder. ``run["robot/state"]`` is a table; see the module's doc."""

    folder: Path
    tables: dict[str, np.ndarray]  # topic below tele/{robot}/ -> table
    kinds: dict[str, str]  # topic -> message kind
    record: dict[str, Any] = field(default_factory=dict)  # run.json
    config: dict[str, dict[str, Any]] = field(default_factory=dict)  # service -> config
    metrics: dict[str, Any] | None = None  # metrics.json, when the report was written

    def __getitem__(self, topic: str) -> np.ndarray:
        try:
            return self.tables[topic]
        except KeyError:
            known = ", ".join(sorted(self.tables))
            raise KeyError(f"{self.folder}: no topic {topic!r}; recorded: {known}") from None

    def topics(self, kind: str) -> list[str]:
        """The recorded topics of one message kind (e.g. every health/<service>)."""
        return [t for t, k in self.kinds.items() if k == kind]

    @property
    def events(self) -> list[dict[str, Any]]:
        """Recorded events in arrival order, as plain dicts."""
        table = self.tables.get("events")
        if table is None:
            return []
        return [{n: _plain(row[n]) for n in ("tick", "t", "kind", "source", "payload")}
                for row in table]  # fmt: skip


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def load_run(folder: str | Path, robot: str = "tello") -> Run:
    """The run in ``folder`` (a ``telelocomotion run`` output, or any folder holding a
    session.mcap). FileNotFoundError names what is missing."""
    folder = Path(folder)
    mcap = folder / SESSION
    if not mcap.is_file():
        raise FileNotFoundError(f"{folder}: no {SESSION} (not a run folder?)")
    keys = Keys(robot)
    rows: dict[str, list[dict[str, Any]]] = {}
    kinds: dict[str, str] = {}
    for rec in read_records(mcap):
        topic = rec.topic.removeprefix(keys.ns + "/")
        rec.data["recv_ns"] = rec.recv_ns
        rows.setdefault(topic, []).append(rec.data)
        kinds[topic] = rec.kind
    tables = {topic: _table(kinds[topic], r) for topic, r in rows.items()}
    run = Run(folder, tables, kinds)
    if (folder / "run.json").is_file():
        run.record = json.loads((folder / "run.json").read_text())
    for path in sorted((folder / "config").glob("*.toml")):
        run.config[path.stem] = tomllib.loads(path.read_text())
    if (folder / "metrics.json").is_file():
        run.metrics = json.loads((folder / "metrics.json").read_text())
    return run
